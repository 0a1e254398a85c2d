"""Is the FG-ARI gap at the frame's edges? Row by row, the share of the arm's pixels the background slot wins, and
column by column at the left and right edges, the share of the background's pixels the pusher's slot wins.

Finding 16 put most of the arm pixels the background slot wins in the frame's top 5 rows; this says how they fall
off with the distance from the edge (a border effect of the decoder's convs would sit in the first rows), for each
SAVi checkpoint (its last slot the background one) on held-out block2block episodes as `slotwm-quality savi` renders
them.

    python benchmarks/cpu_recipe/session22/frame_edges.py --checkpoints <savi ckpt> [...] --episodes 10
"""

# ruff: noqa: E402 (session19's helpers are importable once its folder is on the path)
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "session19"))
from arm_slots import arm_mask, parse_checkpoints_and_episodes, savi_masks_on_held_out_episodes

ROW_GROUPS = ((0, 2), (2, 6), (6, 12), (12, None))
EDGE_COLUMNS = 6


def main() -> None:
    args = parse_checkpoints_and_episodes(__doc__)
    for checkpoint, config, episodes in savi_masks_on_held_out_episodes(args.checkpoints, args.episodes):
        pusher, background = config.savi.num_conditioned_slots - 1, config.savi.num_slots - 1
        arm_per_row = lost_per_row = off_arm_per_column = pusher_per_column = 0
        for episode, masks in episodes:
            slot_labels = masks.argmax(dim=1).numpy()
            arms = arm_mask(episode)
            arm_per_row = arm_per_row + arms.sum(axis=(0, 2))
            lost_per_row = lost_per_row + (arms & (slot_labels == background)).sum(axis=(0, 2))
            scenery = episode.labels == 0
            off_arm_per_column = off_arm_per_column + scenery.sum(axis=(0, 1))
            pusher_per_column = pusher_per_column + (scenery & (slot_labels == pusher)).sum(axis=(0, 1))
        print(checkpoint)
        groups = [
            f"rows {start}-{(stop or len(arm_per_row)) - 1} "
            f"{lost_per_row[start:stop].sum() / max(1, arm_per_row[start:stop].sum()):.0%}"
            for start, stop in ROW_GROUPS
        ]
        print("  arm pixels the background slot wins: " + ", ".join(groups))
        share = pusher_per_column / np.maximum(1, off_arm_per_column)
        print(
            "  board/floor pixels the pusher's slot wins, left columns "
            + " ".join(f"{value:.0%}" for value in share[:EDGE_COLUMNS])
            + ", right columns "
            + " ".join(f"{value:.0%}" for value in share[-EDGE_COLUMNS:])
            + f", all {(pusher_per_column.sum() / off_arm_per_column.sum()):.1%}"
        )


if __name__ == "__main__":
    main()
