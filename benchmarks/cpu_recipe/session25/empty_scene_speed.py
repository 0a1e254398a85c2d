"""What the static slot's empty-scene picture and the foreground loss weight cost: seconds per SAVi training step
(forward, backward, Adam) of configs/cpu/savi.json's SAVi with both (the recipe's since Session 25), with the picture
only, and with neither (Session 24's recipe), batch 8 of 3-frame clips, one thread, interleaved rounds so that a
shared machine's load falls on all alike (random frames and picture: the cost does not depend on them).

    python benchmarks/cpu_recipe/session25/empty_scene_speed.py --rounds 20
"""

# ruff: noqa: E402 (session20's timing loop is importable once its folder is on the path)
import argparse
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "session20"))
from decoder_resolution_speed import seconds_per_step

VARIANTS = {
    "the picture + foreground weight (the recipe's)": {},
    "the picture only": {"foreground_loss_weight": 0.0},
    "neither (Session 24's recipe)": {"foreground_loss_weight": 0.0, "static_slot_background": False},
}


def random_picture(model) -> None:
    if model.config.static_slot_background:
        model.set_background(torch.rand(3, model.config.image_size, model.config.image_size) * 2 - 1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=20)
    args = parser.parse_args()
    seconds = seconds_per_step(VARIANTS, args.rounds, prepare=random_picture)
    reference = sum(seconds["neither (Session 24's recipe)"]) / args.rounds
    for name, times in seconds.items():
        mean = sum(times) / args.rounds
        print(f"{name}: {mean:.3f} s/step, {mean / reference:.3f}x Session 24's recipe")


if __name__ == "__main__":
    main()
