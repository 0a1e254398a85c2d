"""What drawing the slots at the full 64 x 64 costs: seconds per SAVi training step (forward, backward, Adam) of
configs/cpu/savi.json's SAVi with its 32-px decoder (bilinearly upsampled, or with `decoder_learned_upsampling`) and
with a 64-px one, batch 8 of 3-frame clips, one thread, interleaved rounds so that a shared machine's load falls on
all alike (random frames: the cost does not depend on them).

    python benchmarks/cpu_recipe/session20/decoder_resolution_speed.py --rounds 5
"""

import argparse
import json
import time
from pathlib import Path

import torch

from lerobot_slotwm.nn.savi import SAVi, SAViConfig

CONFIG = Path(__file__).resolve().parents[3] / "configs" / "cpu" / "savi.json"
VARIANTS = {
    "32-px decoder (the recipe's)": {},
    "32-px decoder + learned upsampling": {"decoder_learned_upsampling": True},
    "64-px decoder, broadcast 8": {"decoder_resolution": 64},
    "64-px decoder, broadcast 16": {"decoder_resolution": 64, "decoder_broadcast_size": 16},
    # Session 21: half the channels make each layer 4x cheaper, so the 64-px decoder has the 32-px one's FLOPs.
    "64-px decoder, 16 channels": {"decoder_resolution": 64, "decoder_channels": 16},
    "64-px decoder, 24 channels": {"decoder_resolution": 64, "decoder_channels": 24},
    # Session 22: the 32-px decoder drawing half a cell / a cell beyond each side of the frame (cropped off).
    "32-px decoder, margin 0.5 cell": {"decoder_margin": 0.5},
    "32-px decoder, margin 1 cell": {"decoder_margin": 1.0},
}


def seconds_per_step(variants: dict[str, dict], rounds: int, prepare=None) -> dict[str, list[float]]:
    """Seconds per training step of configs/cpu/savi.json's SAVi with each variant's overrides, one thread,
    interleaved rounds after a warm-up one; `prepare(model)` is called on each model once built."""
    torch.set_num_threads(1)
    sizes = json.loads(CONFIG.read_text())["policy"]["savi"]
    sizes["encoder_strides"] = tuple(sizes["encoder_strides"])
    models = {}
    for name, overrides in variants.items():
        model = SAVi(SAViConfig(**{**sizes, **overrides}))
        if prepare is not None:
            prepare(model)
        models[name] = model, torch.optim.Adam(model.parameters(), lr=1e-3)
    config = next(iter(models.values()))[0].config
    video = torch.rand(8, config.clip_len, 3, config.image_size, config.image_size) * 2 - 1
    positions = torch.rand(8, config.clip_len, config.num_conditioned_slots, 2)
    seconds = {name: [] for name in models}
    for round_index in range(rounds + 1):  # round 0 warms up
        for name, (model, optimizer) in models.items():
            start = time.perf_counter()
            model(video, positions)["loss"].backward()
            optimizer.step()
            optimizer.zero_grad()
            if round_index:
                seconds[name].append(time.perf_counter() - start)
    return seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    seconds = seconds_per_step(VARIANTS, args.rounds)
    reference = sum(next(iter(seconds.values()))) / args.rounds
    for name, times in seconds.items():
        mean = sum(times) / args.rounds
        print(f"{name}: {mean:.3f} s/step, {mean / reference:.2f}x the recipe's")


if __name__ == "__main__":
    main()
