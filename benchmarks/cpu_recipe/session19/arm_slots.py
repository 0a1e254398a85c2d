"""Which slots draw the arm: does a second learned slot take the arm whole (issue 5's FG-ARI gap, Finding 13)?

For each SAVi checkpoint, on held-out block2block episodes rendered as `slotwm-quality savi` renders them: FG-ARI and
mBO of its masks, and the share of the arm's pixels and of the background's (board and floor) that each slot wins.

    python benchmarks/cpu_recipe/session19/arm_slots.py --checkpoints <savi ckpt> [<savi ckpt> ...] --episodes 5
"""

import argparse

import numpy as np
import torch

from lerobot_slotwm.quality.checkpoints import load_savi_from, read_stage_checkpoint
from lerobot_slotwm.quality.episodes import DEFAULT_HELD_OUT_SEED, render_episodes
from lerobot_slotwm.quality.metrics import fg_ari, mean_best_overlap
from lerobot_slotwm.quality.savi_report import run_savi


def shares(slot_labels: np.ndarray, where: np.ndarray, num_slots: int) -> np.ndarray:
    return np.bincount(slot_labels[where], minlength=num_slots) / max(1, where.sum())


def arm_mask(episode) -> np.ndarray:
    """(T, H, W) bool: where the episode's segmentation shows the arm (label 0 is the background, i + 1 object i)."""
    return episode.labels == episode.object_names.index("arm") + 1


def checkpoints_and_episodes_parser(description: str) -> argparse.ArgumentParser:
    """The arguments every arm script takes; a script with more adds them to this parser."""
    parser = argparse.ArgumentParser(description=description, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoints", nargs="+", required=True)
    parser.add_argument("--episodes", type=int, default=5)
    return parser


def parse_checkpoints_and_episodes(description: str) -> argparse.Namespace:
    return checkpoints_and_episodes_parser(description).parse_args()


def savi_masks_on_held_out_episodes(checkpoints: list[str], episodes: int):
    """For each SAVi checkpoint: (checkpoint, its config, [(episode, slot masks (T, K, H, W))]) on the held-out
    block2block episodes, rendered once per image size and shared by the checkpoints of that size."""
    torch.set_num_threads(1)
    seeds = list(range(DEFAULT_HELD_OUT_SEED, DEFAULT_HELD_OUT_SEED + episodes))
    scenes_by_size = {}
    for checkpoint in checkpoints:
        config, state = read_stage_checkpoint(checkpoint)
        savi, size = load_savi_from(config, state, "cpu"), config.savi.image_size
        if size not in scenes_by_size:
            scenes_by_size[size] = list(render_episodes("block2block", "4", size, seeds, 100))
        yield (
            checkpoint,
            config,
            [
                (episode, run_savi(savi, episode.frames, episode.first_object_locations, "cpu")[1])
                for episode in scenes_by_size[size]
            ],
        )


def main() -> None:
    args = parse_checkpoints_and_episodes(__doc__)
    for checkpoint, config, episodes in savi_masks_on_held_out_episodes(args.checkpoints, args.episodes):
        num_slots = config.savi.num_slots
        scores, arm_shares, background_shares = [], [], []
        for episode, masks in episodes:
            slot_labels, true_labels = masks.argmax(dim=1).numpy(), episode.labels
            foreground, arm = true_labels > 0, arm_mask(episode)
            scores.append(
                (fg_ari(true_labels, slot_labels, foreground), mean_best_overlap(true_labels, slot_labels, foreground))
            )
            arm_shares.append(shares(slot_labels, arm, num_slots))
            background_shares.append(shares(slot_labels, ~foreground, num_slots))
        fg, mbo = np.mean(scores, axis=0)
        arm_share, background_share = np.mean(arm_shares, axis=0), np.mean(background_shares, axis=0)
        print(
            f"{checkpoint}\n  FG-ARI {fg:.3f}, mBO {mbo:.3f} ({num_slots} slots, "
            f"{config.savi.num_conditioned_slots} conditioned, the last of them the pusher)"
        )
        print("  arm pixels per slot:        " + " ".join(f"{share:4.0%}" for share in arm_share))
        print("  background pixels per slot: " + " ".join(f"{share:4.0%}" for share in background_share), flush=True)


if __name__ == "__main__":
    main()
