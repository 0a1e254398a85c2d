"""How much of FG-ARI's gap is the arm, and what the pusher slot's prior width does to it at inference.

For a position-tracking SAVi checkpoint, on held-out episodes (as `slotwm-quality savi` renders them): FG-ARI and mBO
with the last conditioned slot's (the pusher's) tracking width set to each of --widths at inference (no retraining),
the shares of the arm's pixels that the pusher's slot and the learned (unconditioned) slots win, and the FG-ARI the
same slots would score if every arm pixel went to the pusher's slot (the arm's share of the foreground beside it).

    python benchmarks/cpu_recipe/session11/arm_width.py --checkpoint <savi ckpt> --widths 0.08 0.5 1.0 --episodes 5
"""

import argparse

import numpy as np
import torch

from lerobot_slotwm.quality.checkpoints import load_savi_from, read_stage_checkpoint
from lerobot_slotwm.quality.episodes import DEFAULT_HELD_OUT_SEED, render_episodes
from lerobot_slotwm.quality.metrics import fg_ari, mean_best_overlap
from lerobot_slotwm.quality.savi_report import run_savi


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", required=True)
    parser.add_argument("--widths", type=float, nargs="+", required=True)
    parser.add_argument("--episodes", type=int, default=5)
    args = parser.parse_args()
    torch.set_num_threads(1)
    config, state = read_stage_checkpoint(args.checkpoint)
    savi = load_savi_from(config, state, "cpu")
    seeds = list(range(DEFAULT_HELD_OUT_SEED, DEFAULT_HELD_OUT_SEED + args.episodes))
    scenes = list(render_episodes("block2block", "4", config.savi.image_size, seeds, 100))
    pusher_slot = config.savi.num_conditioned_slots - 1
    for width in args.widths:
        savi.slot_attention.last_tracking_width = width
        scores = []
        for episode in scenes:
            _, masks, _, _ = run_savi(savi, episode.frames, episode.first_object_locations, "cpu")
            slot_labels, true_labels = masks.argmax(dim=1).numpy(), episode.labels
            foreground, arm = true_labels > 0, true_labels == episode.object_names.index("arm") + 1
            arm_to_pusher = np.where(arm, pusher_slot, slot_labels)
            scores.append((
                fg_ari(true_labels, slot_labels, foreground), mean_best_overlap(true_labels, slot_labels, foreground),
                (slot_labels[arm] == pusher_slot).mean(), (slot_labels[arm] > pusher_slot).mean(),
                fg_ari(true_labels, arm_to_pusher, foreground),
                arm.sum() / foreground.sum(),
            ))  # fmt: skip
        fg, mbo, arm_won, arm_learned, fg_arm, arm_share = np.mean(scores, axis=0)
        print(
            f"pusher width {width}: FG-ARI {fg:.3f}, mBO {mbo:.3f}, arm pixels in the pusher's slot {arm_won:.0%}, "
            f"in the learned slots {arm_learned:.0%}; "
            f"with the arm all in it: FG-ARI {fg_arm:.3f} (arm {arm_share:.0%} of the foreground)",
            flush=True,
        )


if __name__ == "__main__":
    main()
