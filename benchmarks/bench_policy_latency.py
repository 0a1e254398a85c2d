"""Milliseconds per `select_action` of slotwm against LeRobot's ACT and Diffusion Policy, called as lerobot-eval calls
them, measured in one run.

    python benchmarks/bench_policy_latency.py --fresh slotwm-cpu act --num-future 0 1 5 10
    python benchmarks/bench_policy_latency.py --out latency.json \\
        --policy outputs/recipe/train/no_world_model/checkpoints/last/pretrained_model \\
        --policy outputs/recipe/train/act/checkpoints/last/pretrained_model

A candidate is a trained checkpoint (`--policy`, any LeRobot policy) or a randomly initialised policy (`--fresh`):
slotwm at the sizes of configs/cpu/ or configs/paper/, once per `--num-future` (Table 1's rows), and ACT and Diffusion
Policy with the flags Table 1 trains them with. For each, one env (block2block, 4 blocks, at the policy's image size)
is reset and its first observation goes through lerobot-eval's steps (preprocess_observation, the task, the env's
and the policy's processors); then the policy's own `select_action` is timed alone, processors left out. The
candidates take turns, one round each at a time, so that a shared machine's load falls on all of them alike; a round
is whole action chunks. A chunking policy (ACT, Diffusion Policy) runs its model on the first call of a chunk and pops
queued actions on the others: its mean over all calls is its cost per env step, its "model call" the first calls.
slotwm runs its whole model (SAVi's step, the world model's rollout, the decoder) on every call. The warm-up round
pays what is paid once (allocations; slotwm encodes and caches a new instruction).
"""

# ruff: noqa: E402 (OMP_WAIT_POLICY must be set before torch is imported)
import os

# Idle OpenMP threads sleep instead of spinning: on a shared machine whose cores are all busy, spinning threads made
# 2-thread steps 10-40x slower than 1-thread ones. Set it yourself to override.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse
import tempfile
from pathlib import Path

from fresh_policies import add_candidate_arguments, candidates, check_candidate_arguments, set_threads, write_summaries
from lerobot.utils.import_utils import register_third_party_plugins

from lerobot_slotwm.quality.latency import measure, print_table


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_candidate_arguments(parser)
    parser.add_argument("--rounds", type=int, default=5, help="timed rounds per candidate, after one warm-up round")
    parser.add_argument("--calls-per-round", type=int, default=8, help="calls per round, rounded up to whole chunks")
    parser.add_argument("--seed", type=int, default=0, help="seed of the episode whose first observation is used")
    args = parser.parse_args(argv)
    check_candidate_arguments(parser, args, counts=("rounds", "calls_per_round"))
    return args


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    print(f"{set_threads(args.threads)}, OMP_WAIT_POLICY={os.environ['OMP_WAIT_POLICY']}", flush=True)
    register_third_party_plugins()  # the slotwm policy type, as a lerobot command registers it
    with tempfile.TemporaryDirectory(prefix="slotwm_latency_") as tmp:
        summaries = measure(candidates(args, Path(tmp)), args.rounds, args.calls_per_round, args.seed)
    print_table(summaries)
    if args.out:
        write_summaries(args.out, summaries)


if __name__ == "__main__":
    main()
