"""Steps per second of the Language-Table simulator, with rendering, at several image sizes.

Run by hand, never by the tests:

    .venv/bin/python benchmarks/bench_sim_speed.py
    .venv/bin/python benchmarks/bench_sim_speed.py --steps 400 --sizes 180x320 96x96

Each size runs one env in this process (one core: PyBullet's DIRECT mode is single-threaded) on
episodes of random 3 cm steps, the original's top speed. It prints, per step, the CPU time of this
process (what the 25 ms budget is about, and steadier than the wall clock on a shared machine)
and the wall time, then the physics alone (IK + 24 sub-steps, no camera) and a reset.
"""

import argparse
import time

import numpy as np
import pybullet

from lerobot_slotwm.sim.env import LanguageTableEnv

DEFAULT_SIZES = ("180x320", "128x128", "96x96", "64x64")
EPISODE_STEPS = 50


def parse_size(text: str) -> tuple[int, int]:
    try:
        height, width = (int(part) for part in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"a size is HEIGHTxWIDTH, e.g. 180x320; got {text!r}") from None
    return height, width


def time_steps(env: LanguageTableEnv, steps: int, seed: int) -> tuple[float, float]:
    """(CPU seconds, wall seconds) per env step, resets excluded."""
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    cpu = wall = 0.0
    for index in range(steps):
        if index % EPISODE_STEPS == EPISODE_STEPS - 1:
            env.reset(seed=seed + index)
        action = rng.uniform(-0.03, 0.03, size=2).astype(np.float32)
        cpu_start, wall_start = time.process_time(), time.perf_counter()
        env.step(action)
        cpu += time.process_time() - cpu_start
        wall += time.perf_counter() - wall_start
    return cpu / steps, wall / steps


def time_physics_only(env: LanguageTableEnv, steps: int) -> float:
    """CPU seconds per control step of IK and physics, without the camera."""
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    target = env.effector_target_xy()
    start = time.process_time()
    for _ in range(steps):
        target = np.clip(target + rng.uniform(-0.03, 0.03, size=2), [0.15, -0.3048], [0.6, 0.3048])
        env.scene.drive_effector(target)
    return (time.process_time() - start) / steps


def time_resets(env: LanguageTableEnv, resets: int) -> float:
    start = time.process_time()
    for seed in range(resets):
        env.reset(seed=seed)
    return (time.process_time() - start) / resets


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=200, help="timed env steps per size")
    parser.add_argument("--sizes", type=parse_size, nargs="+", default=[parse_size(s) for s in DEFAULT_SIZES])
    parser.add_argument("--task", default="block2block")
    parser.add_argument("--blocks", default="4")
    args = parser.parse_args()

    numpy_images = "yes" if pybullet.isNumpyEnabled() else "no (images come back as tuples: ~4 ms slower at 180x320)"
    print(
        f"task {args.task}, blocks {args.blocks}, {args.steps} steps per size; "
        f"PyBullet built with numpy: {numpy_images}"
    )
    print(f"{'size':>9} {'CPU ms/step':>12} {'steps/s (CPU)':>14} {'wall ms/step':>13} {'steps/s (wall)':>15}")
    for height, width in args.sizes:
        env = LanguageTableEnv(task=args.task, blocks=args.blocks, render_height=height, render_width=width)
        cpu, wall = time_steps(env, args.steps, seed=0)
        print(f"{height:>4}x{width:<4} {cpu * 1e3:>12.1f} {1 / cpu:>14.1f} {wall * 1e3:>13.1f} {1 / wall:>15.1f}")
        env.close()

    env = LanguageTableEnv(task=args.task, blocks=args.blocks)
    print(f"physics only (IK + 24 sub-steps): {time_physics_only(env, args.steps) * 1e3:.1f} ms CPU per step")
    print(f"reset (layout, 300 settling sub-steps, goal, first image): {time_resets(env, 20) * 1e3:.0f} ms CPU")
    env.close()


if __name__ == "__main__":
    main()
