"""Does the static background slot win the arm where the arm nearly always is? By how often each pixel shows the arm.

A static background slot (`static_learned_slots`) draws the same picture in every frame, so it can learn to paint
the arm's colour at pixels the arm covers in most frames, such as where the forearm enters the top of the view; there
it wins against the pusher's slot without being wrong often. For each SAVi checkpoint (its last slot the background
one), on held-out block2block episodes as `slotwm-quality savi` renders them: each pixel's arm frequency (the share of
all frames in which it shows the arm), and per frequency bin the share of the arm's pixels in that bin and the share
of those the background slot wins, for the top 5 rows and below.

    python benchmarks/cpu_recipe/session23/arm_frequency.py --checkpoints <savi ckpt> [...] --episodes 10
"""

# ruff: noqa: E402 (session19's helpers are importable once its folder is on the path)
import itertools
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "session19"))
from arm_slots import arm_mask, parse_checkpoints_and_episodes, savi_masks_on_held_out_episodes

FREQUENCY_BINS = (0.0, 0.1, 0.25, 0.5, 1.01)
TOP_ROWS = 5


def main() -> None:
    args = parse_checkpoints_and_episodes(__doc__)
    for checkpoint, config, episodes in savi_masks_on_held_out_episodes(args.checkpoints, args.episodes):
        background = config.savi.num_slots - 1
        arms = np.concatenate([arm_mask(episode) for episode, _ in episodes])
        lost = arms & np.concatenate([masks.argmax(dim=1).numpy() == background for _, masks in episodes])
        frequency = np.broadcast_to(arms.mean(axis=0), arms.shape)
        rows = np.arange(arms.shape[1])[None, :, None]
        print(checkpoint)
        for name, region in (("top 5 rows", rows < TOP_ROWS), ("below", rows >= TOP_ROWS)):
            region = np.broadcast_to(region, arms.shape)
            arm_in_region = max(1, (arms & region).sum())
            cells = []
            for low, high in itertools.pairwise(FREQUENCY_BINS):
                in_bin = arms & region & (frequency >= low) & (frequency < high)
                cells.append(
                    f"[{low:.2f}, {min(high, 1):.2f}) {in_bin.sum() / arm_in_region:.0%} of the arm, "
                    f"{(lost & in_bin).sum() / max(1, in_bin.sum()):.0%} lost"
                )
            print(f"  {name}: " + "; ".join(cells), flush=True)


if __name__ == "__main__":
    main()
