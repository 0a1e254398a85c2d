"""Evaluation episodes per second of slotwm against LeRobot's ACT and Diffusion Policy, in lerobot-eval's own loop,
measured in one run.

    python benchmarks/bench_eval_speed.py --fresh slotwm-cpu act diffusion --num-future 0 10
    python benchmarks/bench_eval_speed.py --episode-length 200 \\
        --policy outputs/recipe/train/no_world_model/checkpoints/last/pretrained_model \\
        --policy outputs/recipe/train/act/checkpoints/last/pretrained_model

Each candidate (as in bench_policy_latency.py: trained checkpoints or fresh policies), in each round, gets a batch of
envs as lerobot-eval builds them (block2block, 4 blocks, the policy's image size and inputs, `--batch-size` envs,
async) and runs lerobot-eval's `eval_policy` on one batch of episodes from the same seeds. The candidates take turns,
a round each at a time, so that a shared machine's load falls on all of them alike; env start-up is not timed.
A vectorised batch lasts until its longest episode ends, so a policy that succeeds early evaluates faster: fresh
policies never succeed and run every episode to `--episode-length`, which makes their rates the cost of the same
env steps. The table also gives milliseconds per vector-env step (one action for every env of the batch).
"""

# ruff: noqa: E402 (OMP_WAIT_POLICY must be set before torch is imported)
import os

# Idle OpenMP threads sleep instead of spinning: on a shared machine whose cores are all busy, spinning threads made
# 2-thread steps 10-40x slower than 1-thread ones. Set it yourself to override.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse
import dataclasses
import statistics
import tempfile
import time
from pathlib import Path

import torch
from fresh_policies import add_candidate_arguments, candidates, check_candidate_arguments, set_threads, write_summaries
from lerobot.envs.factory import make_env
from lerobot.envs.utils import close_envs
from lerobot.scripts.lerobot_eval import eval_policy
from lerobot.utils.import_utils import register_third_party_plugins

from lerobot_slotwm.quality.latency import EvalPolicy


class CountedSteps:
    """A vector env whose `step` calls are counted: the env steps a round took."""

    def __init__(self, env):
        self.steps = 0
        self._step = env.step
        env.step = self.step

    def step(self, actions):
        self.steps += 1
        return self._step(actions)


class EvalRound:
    """One candidate's rounds of lerobot-eval's `eval_policy`, each on envs of its own, made before the clock starts
    and closed after it stops: one candidate's env processes alive at a time (ten per candidate at once filled
    24 GB)."""

    def __init__(self, name: str, caller: EvalPolicy, args: argparse.Namespace):
        self.name, self.caller, self.episodes, self.seed = name, caller, args.batch_size, args.seed
        self.env_config = dataclasses.replace(caller.env_config, episode_length=args.episode_length)
        self.async_envs = args.async_envs
        self.samples: list[dict] = []

    @torch.no_grad()
    def run(self, timed: bool = True) -> None:
        envs = make_env(self.env_config, n_envs=self.episodes, use_async_envs=self.async_envs)
        try:
            (env,) = (env for suite in envs.values() for env in suite.values())
            counter, caller = CountedSteps(env), self.caller
            start = time.perf_counter()
            info = eval_policy(
                env, caller.policy, caller.env_preprocessor, caller.env_postprocessor, caller.preprocessor,
                caller.postprocessor, n_episodes=self.episodes, start_seed=self.seed,
            )  # fmt: skip
            seconds = time.perf_counter() - start
        finally:
            close_envs(envs)
        if timed:
            successes = sum(episode["success"] for episode in info["per_episode"])
            self.samples.append({"seconds": seconds, "vector_steps": counter.steps, "successes": successes})

    def summary(self) -> dict:
        seconds = sum(sample["seconds"] for sample in self.samples)
        steps = sum(sample["vector_steps"] for sample in self.samples)
        return {
            "policy": self.name,
            "episodes": self.episodes * len(self.samples),
            "seconds": seconds,
            "episodes_per_s": self.episodes * len(self.samples) / seconds,
            "ms_per_vector_step": 1000 * seconds / steps,
            "ms_per_vector_step_median": statistics.median(
                1000 * sample["seconds"] / sample["vector_steps"] for sample in self.samples
            ),
            "successes": sum(sample["successes"] for sample in self.samples),
            "samples": self.samples,
        }


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_candidate_arguments(parser)
    parser.add_argument("--rounds", type=int, default=3, help="timed rounds per candidate, after one warm-up round")
    parser.add_argument("--batch-size", type=int, default=10, help="envs per candidate: the episodes of a round")
    parser.add_argument("--episode-length", type=int, default=40, help="env steps at most per episode")
    parser.add_argument("--async-envs", action=argparse.BooleanOptionalAction, default=True,
                        help="one process per env, as lerobot-eval --eval.use_async_envs=true")  # fmt: skip
    parser.add_argument("--seed", type=int, default=1000000, help="seed of each round's first episode")
    args = parser.parse_args(argv)
    check_candidate_arguments(parser, args, counts=("rounds", "batch_size", "episode_length"))
    return args


def print_table(summaries: list[dict]) -> None:
    reference = summaries[0]
    print(f"\n| policy | episodes | successes | episodes/s | ms per vector-env step | time / {reference['policy']}'s |")
    print("|---|---|---|---|---|---|")
    for s in summaries:
        print(
            f"| {s['policy']} | {s['episodes']} | {s['successes']} | {s['episodes_per_s']:.3f} | "
            f"{s['ms_per_vector_step']:.1f} | {reference['episodes_per_s'] / s['episodes_per_s']:.3g}x |"
        )


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    print(f"{set_threads(args.threads)}, OMP_WAIT_POLICY={os.environ['OMP_WAIT_POLICY']}", flush=True)
    register_third_party_plugins()  # the slotwm policy type and our env, as a lerobot command registers them
    with tempfile.TemporaryDirectory(prefix="slotwm_eval_speed_") as tmp:
        rounds = [EvalRound(name, caller, args) for name, caller in candidates(args, Path(tmp))]
        for round_index in range(args.rounds + 1):  # round 0 is the warm-up
            for candidate in rounds:
                candidate.run(timed=round_index > 0)
            print(f"  round {round_index}/{args.rounds} done", flush=True)
    summaries = [candidate.summary() for candidate in rounds]
    print_table(summaries)
    if args.out:
        write_summaries(args.out, summaries)


if __name__ == "__main__":
    main()
