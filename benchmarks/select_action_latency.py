"""Milliseconds per `select_action` of one trained policy, called the way lerobot-eval calls it.

    python benchmarks/select_action_latency.py --policy outputs/reproduce/train/ours/checkpoints/last/pretrained_model \
        --out latency.json

One env (block2block, 4 blocks, 64x64) is reset and its observation goes through the same steps as in lerobot-eval's
rollout (preprocess_observation, the task string, the env's and the policy's processors); then `select_action` is
called `--calls` times on it (rounded up to whole action chunks) and timed alone, processors left out. A chunking
policy (Diffusion Policy, ACT) runs its model on the first call of each chunk and pops queued actions on the others,
so the mean over whole chunks is its cost per env step and the max is one model call. The env is not stepped: the
timing is the policy's, not the simulator's. benchmarks/bench_policy_latency.py times randomly initialised models at
several sizes instead; this one times the checkpoints a run trained.
"""

# ruff: noqa: E402 (OMP_WAIT_POLICY must be set before torch is imported)
import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # see bench_policy_latency.py

import argparse
import json
import math
import statistics
from pathlib import Path

import torch
from bench_policy_latency import Stopwatch
from lerobot.envs.utils import NEW_ROLLOUT_OPTION
from on_policy_action_error import LoadedPolicy

from lerobot_slotwm.demo import IMAGE_SIZE
from lerobot_slotwm.env_config import LanguageTableEnvConfig


@torch.no_grad()
def time_select_action(policy_path: Path, calls: int, seed: int) -> dict:
    env_config = LanguageTableEnvConfig(observation_height=IMAGE_SIZE, observation_width=IMAGE_SIZE)
    loaded = LoadedPolicy(policy_path, env_config)
    policy = loaded.policy
    env = env_config.create_envs(1)[env_config.type][0]
    try:  # the first observation of a seeded episode, as lerobot-eval's rollout hands it to `select_action`
        raw, _ = env.reset(seed=[seed], options={NEW_ROLLOUT_OPTION: True})
        observation = loaded.observe(raw, list(env.call("task_description")))
    finally:
        env.close()

    chunk = getattr(policy.config, "n_action_steps", 1)  # LeRobot's name for the actions one model call yields
    calls = chunk * math.ceil(calls / chunk)
    policy.reset()
    for _ in range(chunk):  # warm-up: first calls allocate, and slotwm encodes (then caches) the instruction
        policy.select_action(dict(observation))
    policy.reset()
    samples: dict[str, list[float]] = {}
    for _ in range(calls):
        times, stopwatch = {}, Stopwatch()
        policy.select_action(dict(observation))
        stopwatch.lap(times, "select_action")
        for key, value in times.items():
            samples.setdefault(key, []).append(value)
    wall, cpu = samples["select_action"], samples["select_action cpu"]
    return {
        "policy": str(policy_path),
        "type": policy.config.type,
        "chunk": chunk,
        "calls": calls,
        "torch_threads": torch.get_num_threads(),
        "wall_ms_mean": statistics.mean(wall),
        "wall_ms_median": statistics.median(wall),
        "wall_ms_max": max(wall),
        "cpu_ms_mean": statistics.mean(cpu),
        "wall_ms": wall,
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", type=Path, required=True, help="a pretrained_model folder (any LeRobot policy)")
    parser.add_argument("--out", type=Path, required=True, help="JSON file to write")
    parser.add_argument("--calls", type=int, default=20, help="timed calls, rounded up to whole action chunks")
    parser.add_argument("--seed", type=int, default=0, help="seed of the episode whose first observation is used")
    args = parser.parse_args(argv)
    if not (args.policy / "config.json").exists():
        parser.error(f"--policy {args.policy} has no config.json: pass a .../pretrained_model folder")
    if args.calls < 1:
        parser.error(f"--calls must be at least 1, got {args.calls}")
    result = time_select_action(args.policy, args.calls, args.seed)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(
        f"{result['type']}: select_action {result['wall_ms_mean']:.1f} ms mean, {result['wall_ms_max']:.1f} ms max "
        f"over {result['calls']} calls (chunk {result['chunk']}); wrote {args.out}"
    )


if __name__ == "__main__":
    main()
