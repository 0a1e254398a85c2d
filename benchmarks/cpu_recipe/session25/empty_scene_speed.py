"""What the static slot's empty-scene picture and the foreground loss weight cost: seconds per SAVi training step
(forward, backward, Adam) of configs/cpu/savi.json's SAVi with both (the recipe's since Session 25), with the picture
only, and with neither (Session 24's recipe), batch 8 of 3-frame clips, one thread, interleaved rounds so that a
shared machine's load falls on all alike (random frames and picture: the cost does not depend on them).

    python benchmarks/cpu_recipe/session25/empty_scene_speed.py --rounds 20
"""

import argparse
import json
import time
from pathlib import Path

import torch

from lerobot_slotwm.nn.savi import SAVi, SAViConfig

CONFIG = Path(__file__).resolve().parents[3] / "configs" / "cpu" / "savi.json"
VARIANTS = {
    "the picture + foreground weight (the recipe's)": {},
    "the picture only": {"foreground_loss_weight": 0.0},
    "neither (Session 24's recipe)": {"foreground_loss_weight": 0.0, "static_slot_background": False},
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=20)
    args = parser.parse_args()
    torch.set_num_threads(1)
    sizes = json.loads(CONFIG.read_text())["policy"]["savi"]
    sizes["encoder_strides"] = tuple(sizes["encoder_strides"])
    models = {}
    for name, overrides in VARIANTS.items():
        model = SAVi(SAViConfig(**{**sizes, **overrides}))
        if model.config.static_slot_background:
            model.set_background(torch.rand(3, model.config.image_size, model.config.image_size) * 2 - 1)
        models[name] = model, torch.optim.Adam(model.parameters(), lr=1e-3)
    config = next(iter(models.values()))[0].config
    video = torch.rand(8, config.clip_len, 3, config.image_size, config.image_size) * 2 - 1
    positions = torch.rand(8, config.clip_len, config.num_conditioned_slots, 2)
    seconds = {name: [] for name in models}
    for round_index in range(args.rounds + 1):  # round 0 warms up
        for name, (model, optimizer) in models.items():
            start = time.perf_counter()
            model(video, positions)["loss"].backward()
            optimizer.step()
            optimizer.zero_grad()
            if round_index:
                seconds[name].append(time.perf_counter() - start)
    reference = sum(seconds["neither (Session 24's recipe)"]) / args.rounds
    for name, times in seconds.items():
        mean = sum(times) / args.rounds
        print(f"{name}: {mean:.3f} s/step, {mean / reference:.3f}x Session 24's recipe")


if __name__ == "__main__":
    main()
