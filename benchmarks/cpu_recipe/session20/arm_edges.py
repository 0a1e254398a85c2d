"""Where the background slot wins the arm: on the arm's 1-pixel boundary or inside it (issue 5's FG-ARI gap)?

For each SAVi checkpoint (its last slot the learned, background one), on held-out block2block episodes rendered as
`slotwm-quality savi` renders them: of the arm's pixels, the share on its boundary (an arm pixel with a non-arm one
among its 8 neighbours) and the share of boundary and of interior pixels that the last slot wins in the masks (what
FG-ARI scores); and FG-ARI as scored, and with the boundary pixels the last slot wins given to the pusher's slot
instead (an upper bound on what sharper masks of the arm's outline would buy).

    python benchmarks/cpu_recipe/session20/arm_edges.py --checkpoints <savi ckpt> [<savi ckpt> ...] --episodes 5
"""

# ruff: noqa: E402 (session19's helpers are importable once its folder is on the path)
import sys
from pathlib import Path

import numpy as np
from scipy.ndimage import binary_erosion

from lerobot_slotwm.quality.metrics import fg_ari

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "session19"))
from arm_slots import arm_mask, parse_checkpoints_and_episodes, savi_masks_on_held_out_episodes


def main() -> None:
    args = parse_checkpoints_and_episodes(__doc__)
    for checkpoint, config, episodes in savi_masks_on_held_out_episodes(args.checkpoints, args.episodes):
        arm_pixels = edge_pixels = edge_won = interior_won = 0
        scores, scores_sharp = [], []
        pusher = config.savi.num_conditioned_slots - 1
        for episode, masks in episodes:
            slot_labels = masks.argmax(dim=1).numpy()
            arms = arm_mask(episode)
            edges = arms & ~binary_erosion(arms, structure=np.ones((1, 3, 3), bool))  # each frame's own outline
            won = slot_labels == masks.shape[1] - 1
            arm_pixels, edge_pixels = arm_pixels + arms.sum(), edge_pixels + edges.sum()
            edge_won, interior_won = edge_won + (won & edges).sum(), interior_won + (won & arms & ~edges).sum()
            foreground = episode.labels > 0
            scores.append(fg_ari(episode.labels, slot_labels, foreground))
            scores_sharp.append(fg_ari(episode.labels, np.where(won & edges, pusher, slot_labels), foreground))
        print(
            f"{checkpoint}\n  the last slot wins {(edge_won + interior_won) / arm_pixels:.0%} of the arm's pixels, "
            f"{edge_won / (edge_won + interior_won):.0%} of them on its boundary; the boundary is "
            f"{edge_pixels / arm_pixels:.0%} of the arm, and the last slot wins {edge_won / edge_pixels:.0%} of the "
            f"boundary, {interior_won / (arm_pixels - edge_pixels):.0%} of the interior\n"
            f"  FG-ARI {np.mean(scores):.3f}; with those boundary pixels in the pusher's slot "
            f"{np.mean(scores_sharp):.3f}",
            flush=True,
        )


if __name__ == "__main__":
    main()
