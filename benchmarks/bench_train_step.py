"""Seconds per training iteration of the three slotwm stages against LeRobot's Diffusion Policy and ACT, in one run.

    python benchmarks/bench_train_step.py --presets cpu
    python benchmarks/bench_train_step.py --presets paper --measure-batch savi=1

One iteration is what lerobot-train's `update_policy` does on a CPU: `policy.train()`, `policy.forward(batch)`,
backward, gradient-norm clipping at the config's value, the config's optimizer step (`get_optimizer_preset()` over
`get_optim_params()`), `zero_grad`. The models are randomly initialised (benchmarks/fresh_policies.py: slotwm at the
sizes of configs/<preset>/, DP and ACT with Table 1's flags); the batches are synthetic with the shapes the stage's
dataset windows give:

    savi            observation.images.rgb (B, clip_len, 3, S, S)
                    + observation.object_locations (B, clip_len, n, 2) in [0, 1] if SAVi is conditioned (n slots)
    world_model     observation.slots (B, history + rollout, K, D), task
    action_decoder  observation.slots (B, history, K, D), action (B, 1, 2), task

at the batch sizes of configs/<preset>/<stage>.json. Diffusion Policy and ACT train on their own windows (DP:
n_obs_steps frames and `horizon` actions, ACT: one frame and `chunk_size` actions) at the same batch sizes. The
models take turns, one iteration each at a time, so that the load of a shared machine falls on all of them alike.

`--measure-batch NAME=N` measures NAME (a stage, "act" or "diffusion") at batch N instead and scales the time
linearly to the config's batch (an upper bound: the per-sample cost falls with the batch on a CPU); the table says
where it did.
"""

# ruff: noqa: E402 (OMP_WAIT_POLICY must be set before torch is imported)
import os

# Idle OpenMP threads sleep instead of spinning: on a shared machine whose cores are all busy, spinning threads made
# 2-thread steps 10-40x slower than 1-thread ones. Set it yourself to override.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse
import importlib.util
import json
import statistics
import tempfile
from pathlib import Path

import torch
from fresh_policies import (
    ACTION_DIM,
    BASELINES,
    IMAGE_KEY,
    INSTRUCTIONS,
    OBJECT_LOCATIONS_KEY,
    PRESETS,
    SLOTS_KEY,
    STATE_KEY,
    baseline,
    build_slotwm_stages,
    config_batch_size,
    preset_sizes,
    set_threads,
    text_encoder_for,
    with_num_future,
)
from lerobot.utils.constants import OBS_ENV_STATE

from lerobot_slotwm.configuration_slotwm import STAGES
from lerobot_slotwm.quality.latency import Stopwatch


def tasks(batch_size: int) -> list[str]:
    return [INSTRUCTIONS[index % len(INSTRUCTIONS)] for index in range(batch_size)]


def slotwm_batch(policy, batch_size: int) -> dict:
    config = policy.config
    num_slots, slot_dim = config.slots_shape
    if config.stage == "savi":
        size, clip_len = config.savi.image_size, config.savi.clip_len
        batch = {IMAGE_KEY: torch.rand(batch_size, clip_len, 3, size, size)}
        if config.savi.num_conditioned_slots:  # a conditioned SAVi starts from the objects' (row, column)
            batch[OBJECT_LOCATIONS_KEY] = torch.rand(batch_size, clip_len, config.savi.num_conditioned_slots, 2)
        return batch
    frames = config.world_model.history + (config.world_model.rollout if config.stage == "world_model" else 0)
    batch = {SLOTS_KEY: torch.randn(batch_size, frames, num_slots, slot_dim), "task": tasks(batch_size)}
    if config.stage == "action_decoder":
        batch["action"] = torch.randn(batch_size, 1, ACTION_DIM)
    return batch


def baseline_batch(policy, batch_size: int, image_size: int) -> dict:
    """A training window of DP (n_obs_steps frames, horizon actions) or ACT (one frame, chunk_size actions), with
    the instruction's embedding that Table 1's peers read."""
    config = policy.config
    frames = (config.n_obs_steps,) if config.type == "diffusion" else ()
    actions = config.horizon if config.type == "diffusion" else config.chunk_size
    return {
        IMAGE_KEY: torch.rand(batch_size, *frames, 3, image_size, image_size),
        STATE_KEY: torch.rand(batch_size, *frames, config.robot_state_feature.shape[0]),
        OBS_ENV_STATE: torch.randn(batch_size, *frames, config.env_state_feature.shape[0]),
        "action": torch.randn(batch_size, actions, ACTION_DIM),
        "action_is_pad": torch.zeros(batch_size, actions, dtype=torch.bool),
    }


class TrainingIteration:
    """lerobot-train's update_policy, without the accelerator (one CPU process)."""

    def __init__(self, policy, batch: dict):
        self.policy, self.batch = policy, batch
        preset = policy.config.get_optimizer_preset()
        self.grad_clip_norm = preset.grad_clip_norm
        self.optimizer = preset.build(policy.get_optim_params())

    def __call__(self) -> tuple[float, float]:
        """(wall, CPU) milliseconds of one iteration."""
        stopwatch = Stopwatch()
        self.policy.train()
        loss, _ = self.policy.forward(dict(self.batch))
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.policy.parameters(), self.grad_clip_norm)
        self.optimizer.step()
        self.optimizer.zero_grad()
        return stopwatch.lap()


def parse_measure_batch(values: list[str]) -> dict[str, int]:
    names = (*STAGES, *BASELINES)
    result = {}
    for value in values:
        name, _, number = value.partition("=")
        if name not in names or not number.isdigit() or int(number) < 1:
            raise argparse.ArgumentTypeError(
                f"--measure-batch takes NAME=N with N >= 1 and NAME one of {list(names)}; got {value!r}"
            )
        result[name] = int(number)
    return result


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (make recipe: 2 for SAVi, 1 otherwise)")
    parser.add_argument("--presets", nargs="+", default=["cpu"], choices=PRESETS)
    parser.add_argument("--stages", nargs="+", default=list(STAGES), choices=list(STAGES))
    parser.add_argument("--baselines", nargs="*", default=list(BASELINES), choices=list(BASELINES))
    parser.add_argument(
        "--num-future", type=int, default=None,
        help="the action decoder's future steps (default: the config's); above 0 it rolls the world model out at "
        "every step, where lerobot-train reads the rollouts `slotwm-data imagine` stored",
    )  # fmt: skip
    parser.add_argument("--iterations", type=int, default=3, help="timed iterations per model (after one warm-up)")
    parser.add_argument("--measure-batch", nargs="*", default=[], metavar="NAME=N")
    parser.add_argument("--paper-text-encoder", help="--presets paper: a local T5-base folder (default: random)")
    parser.add_argument("--json", type=Path, default=None, help="write all samples here")
    args = parser.parse_args(argv)
    try:
        args.measure_batch = parse_measure_batch(args.measure_batch)
    except argparse.ArgumentTypeError as error:
        parser.error(str(error))
    for flag in ("threads", "iterations"):
        if getattr(args, flag) < 1:
            parser.error(f"--{flag} must be at least 1, got {getattr(args, flag)}")
    if args.num_future is not None and args.num_future < 0:
        parser.error(f"--num-future must be >= 0, got {args.num_future}")
    if "diffusion" in args.baselines and importlib.util.find_spec("diffusers") is None:
        parser.error(
            "the diffusion baseline needs the diffusers package: pip install -e '.[bench]' (or --baselines act)"
        )
    return args


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    print(f"{set_threads(args.threads)}, OMP_WAIT_POLICY={os.environ['OMP_WAIT_POLICY']}", flush=True)
    candidates = []  # (label, config batch, measured batch, iteration)
    with tempfile.TemporaryDirectory(prefix="slotwm_train_step_") as tmp:
        image_sizes, batch_sizes = set(), set()
        for preset in args.presets:
            workdir, sizes = Path(tmp) / preset, preset_sizes(preset)
            if args.num_future is not None:
                sizes = with_num_future(sizes, args.num_future)
            policies = build_slotwm_stages(
                sizes, text_encoder_for(preset, sizes, workdir, args.paper_text_encoder), workdir
            )
            for stage in args.stages:
                policy, batch_size = policies[stage], config_batch_size(preset, stage)
                measured = min(batch_size, args.measure_batch.get(stage, batch_size))
                label = f"slotwm-{preset} {stage}"
                candidates.append(
                    (label, batch_size, measured, TrainingIteration(policy, slotwm_batch(policy, measured)))
                )
                image_sizes.add(policy.config.savi.image_size)
                batch_sizes.add(batch_size)
        if len(image_sizes) != 1:
            raise SystemExit(
                f"--presets {args.presets} use different image sizes {sorted(image_sizes)}; run them apart"
            )
        image_size = image_sizes.pop()
        for name in args.baselines:
            policy = baseline(name, image_size)
            for batch_size in sorted(batch_sizes):
                measured = min(batch_size, args.measure_batch.get(name, batch_size))
                batch = baseline_batch(policy, measured, image_size)
                candidates.append((name, batch_size, measured, TrainingIteration(policy, batch)))

        samples = {index: [] for index in range(len(candidates))}
        for round_index in range(args.iterations + 1):  # round 0 is the warm-up
            for index, (label, _, measured, iteration) in enumerate(candidates):
                wall, cpu = iteration()
                if round_index > 0:
                    samples[index].append({"iteration": wall, "iteration cpu": cpu})
                print(f"  round {round_index}: {label} batch {measured}: {wall / 1000:.2f} s", flush=True)

    print_table(candidates, samples)
    if args.json:
        rows = [
            {"model": label, "config_batch": batch_size, "measured_batch": measured, "samples_ms": samples[index]}
            for index, (label, batch_size, measured, _) in enumerate(candidates)
        ]
        args.json.write_text(json.dumps(rows, indent=1))


def print_table(candidates, samples) -> None:
    """One row per model and batch; the ratios say how many times longer DP's / ACT's iteration is than this one."""
    medians = {}  # (label, config batch) -> (wall, CPU) seconds per iteration at the config batch
    for index, (label, batch_size, measured, _) in enumerate(candidates):
        scale = batch_size / measured
        medians[(label, batch_size)] = tuple(
            statistics.median(sample[key] for sample in samples[index]) / 1000 * scale
            for key in ("iteration", "iteration cpu")
        )
    print(
        "\n| model | config batch | measured batch | wall median s/iter | wall max s/iter | CPU median s/iter "
        "| s/iter at config batch (wall; CPU) | DP s / this (wall; CPU) | ACT s / this (wall; CPU) |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for index, (label, batch_size, measured, _) in enumerate(candidates):
        wall = [sample["iteration"] / 1000 for sample in samples[index]]
        cpu = [sample["iteration cpu"] / 1000 for sample in samples[index]]
        ours = medians[(label, batch_size)]
        at_config = f"{ours[0]:.3f}; {ours[1]:.3f}"
        if measured != batch_size:
            at_config += f" (x{batch_size / measured:g}, linear estimate)"
        ratios = []
        for peer in ("diffusion", "act"):
            reference = medians.get((peer, batch_size))
            is_baseline = label in BASELINES
            ratios.append(
                ""
                if reference is None or is_baseline
                else f"{reference[0] / ours[0]:.2f}x; {reference[1] / ours[1]:.2f}x"
            )
        print(
            f"| {label} | {batch_size} | {measured} | {statistics.median(wall):.3f} | {max(wall):.3f} "
            f"| {statistics.median(cpu):.3f} | {at_config} | {ratios[0]} | {ratios[1]} |"
        )


if __name__ == "__main__":
    main()
