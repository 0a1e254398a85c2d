"""Where in the frame the background slot wins the arm: in its top rows, or near the effector (issue 5's FG-ARI gap)?

Finding 15 read the arm pixels the background slot wins as the arm's outline. A picture says where they are: mostly
in the frame's top rows, where the xArm's forearm enters the view over the floor (thin links there are all outline).
For each SAVi checkpoint (its last slot the background one), on held-out block2block episodes rendered as
`slotwm-quality savi` renders them: the share of the arm's pixels the last slot wins, the share of those in the top
`--top-rows` rows (and of the arm's pixels there), and FG-ARI as scored and with those top-row pixels given to the
pusher's slot instead (what drawing the forearm would buy). `--picture` writes frames beside what each slot wins of
the arm, for the first episode and checkpoint: red the background slot's, green the pusher's; blue the pusher's
pixels off the arm.

    python benchmarks/cpu_recipe/session21/arm_rows.py --checkpoints <savi ckpt> [...] --episodes 10 --picture a.png
"""

# ruff: noqa: E402 (session19's helpers are importable once its folder is on the path)
import sys
from pathlib import Path

import numpy as np
from PIL import Image

from lerobot_slotwm.quality.metrics import fg_ari

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "session19"))
from arm_slots import arm_mask, checkpoints_and_episodes_parser, savi_masks_on_held_out_episodes

PICTURE_FRAMES = (10, 40, 70)


def main() -> None:
    parser = checkpoints_and_episodes_parser(__doc__)
    parser.add_argument("--top-rows", type=int, default=5)
    parser.add_argument("--picture", type=Path)
    args = parser.parse_args()
    for index, (checkpoint, config, episodes) in enumerate(
        savi_masks_on_held_out_episodes(args.checkpoints, args.episodes)
    ):
        pusher, background = config.savi.num_conditioned_slots - 1, config.savi.num_slots - 1
        arm_pixels = arm_top = lost = lost_top = 0
        scores, scores_with_top = [], []
        for episode_index, (episode, masks) in enumerate(episodes):
            slot_labels = masks.argmax(dim=1).numpy()
            arms = arm_mask(episode)
            top = np.zeros_like(arms)
            top[:, : args.top_rows] = True
            won = arms & (slot_labels == background)
            arm_pixels, arm_top = arm_pixels + arms.sum(), arm_top + (arms & top).sum()
            lost, lost_top = lost + won.sum(), lost_top + (won & top).sum()
            foreground = episode.labels > 0
            scores.append(fg_ari(episode.labels, slot_labels, foreground))
            scores_with_top.append(fg_ari(episode.labels, np.where(won & top, pusher, slot_labels), foreground))
            if args.picture and index == 0 and episode_index == 0:
                save_picture(args.picture, episode.frames, arms, slot_labels, pusher, background)
        print(checkpoint)
        print(
            f"  the background slot wins {lost / arm_pixels:.0%} of the arm's pixels, {lost_top / max(1, lost):.0%} "
            f"of them in the top {args.top_rows} rows (which hold {arm_top / arm_pixels:.0%} of the arm); "
            f"{lost_top / max(1, arm_top):.0%} of the arm there, {(lost - lost_top) / (arm_pixels - arm_top):.0%} "
            f"below"
        )
        print(
            f"  FG-ARI {np.mean(scores):.3f}; "
            f"with those top-row pixels in the pusher's slot {np.mean(scores_with_top):.3f}"
        )


def save_picture(path: Path, frames, arms, slot_labels, pusher: int, background: int) -> None:
    rows = []
    for t in PICTURE_FRAMES:
        wins = np.zeros_like(frames[t])
        wins[..., 0] = 255 * (arms[t] & (slot_labels[t] == background))
        wins[..., 1] = 255 * (arms[t] & (slot_labels[t] == pusher))
        wins[..., 2] = 255 * (~arms[t] & (slot_labels[t] == pusher))
        rows.append(np.concatenate([frames[t], wins], axis=1))
    image = np.concatenate(rows, axis=0)
    Image.fromarray(image).resize((4 * image.shape[1], 4 * image.shape[0]), Image.NEAREST).save(path)
    print(f"picture: {path}")


if __name__ == "__main__":
    main()
