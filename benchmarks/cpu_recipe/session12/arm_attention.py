"""Which slot wins the arm: in slot attention (what each slot reads) and in the decoder's masks (what FG-ARI scores).

For each SAVi checkpoint, on held-out episodes (as `slotwm-quality savi` renders them): FG-ARI and mBO of the masks,
and the shares of the arm's pixels whose attention and whose mask go to the pusher's slot (the last conditioned one)
and to the learned slots. An arm-prior SAVi is anchored on the pusher's location in every frame, as everywhere else.

    python benchmarks/cpu_recipe/session12/arm_attention.py <savi ckpt> [<savi ckpt> ...] --episodes 5
"""

import argparse

import numpy as np
import torch

from lerobot_slotwm.quality.checkpoints import conditioning, load_savi_from, read_stage_checkpoint
from lerobot_slotwm.quality.episodes import DEFAULT_HELD_OUT_SEED, render_episodes
from lerobot_slotwm.quality.metrics import fg_ari, mean_best_overlap


def arm_shares(savi, episode) -> dict[str, float]:
    pusher, arm_id = savi.config.num_conditioned_slots - 1, episode.object_names.index("arm") + 1
    state = savi.initial_state(1, conditioning(savi, episode.object_locations[0], "cpu"))
    rows = {"attention_pusher": [], "attention_learned": [], "mask_pusher": [], "mask_learned": []}
    slot_labels = []
    with torch.no_grad():
        for frame, locations, labels in zip(episode.frames, episode.object_locations, episode.labels, strict=True):
            image = torch.from_numpy(frame).permute(2, 0, 1).float()[None] / 255 * 2 - 1
            anchor = torch.from_numpy(locations[-1:]) if savi.config.arm_prior else None
            slots, attention, state = savi.step(image, state, anchor)
            grid = int(attention.shape[-1] ** 0.5)
            arm_on_grid = (labels[:: labels.shape[0] // grid, :: labels.shape[1] // grid] == arm_id).reshape(-1)
            winner = attention[0].argmax(dim=0).numpy()[arm_on_grid]
            masks = savi.decode(slots)[1][0, :, 0].argmax(dim=0).numpy()
            slot_labels.append(masks)
            for name, won in (("attention", winner), ("mask", masks[labels == arm_id])):
                rows[f"{name}_pusher"].append((won == pusher).mean())
                rows[f"{name}_learned"].append((won > pusher).mean())
    slot_labels, foreground = np.stack(slot_labels), episode.labels > 0
    scores = {name: float(np.mean(values)) for name, values in rows.items()}
    scores["fg_ari"] = fg_ari(episode.labels, slot_labels, foreground)
    scores["mbo"] = mean_best_overlap(episode.labels, slot_labels, foreground)
    return scores


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("checkpoints", nargs="+")
    parser.add_argument("--episodes", type=int, default=5)
    args = parser.parse_args()
    torch.set_num_threads(1)
    seeds = list(range(DEFAULT_HELD_OUT_SEED, DEFAULT_HELD_OUT_SEED + args.episodes))
    scenes = None
    for checkpoint in args.checkpoints:
        config, state = read_stage_checkpoint(checkpoint)
        savi = load_savi_from(config, state, "cpu")
        scenes = scenes or list(render_episodes("block2block", "4", config.savi.image_size, seeds, 100))
        per_episode = [arm_shares(savi, episode) for episode in scenes]
        mean = {key: float(np.mean([scores[key] for scores in per_episode])) for key in per_episode[0]}
        print(
            f"{checkpoint}: FG-ARI {mean['fg_ari']:.3f}, mBO {mean['mbo']:.3f}; arm pixels won by the pusher's slot "
            f"in attention {mean['attention_pusher']:.0%} (learned slots {mean['attention_learned']:.0%}), in the "
            f"masks {mean['mask_pusher']:.0%} (learned {mean['mask_learned']:.0%})",
            flush=True,
        )


if __name__ == "__main__":
    main()
