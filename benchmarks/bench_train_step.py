"""Seconds per training iteration of the three slotwm stages, against LeRobot's Diffusion Policy and ACT.

Run by hand, never by the tests:

    .venv/bin/python benchmarks/bench_train_step.py --presets cpu
    .venv/bin/python benchmarks/bench_train_step.py --presets paper --measure-batch savi=1

One iteration is what lerobot-train's `update_policy` does on a CPU: `policy.train()`, `policy.forward(batch)`,
backward, gradient-norm clipping at the config's value, the config's optimizer step (`get_optimizer_preset()` over
`get_optim_params()`), `zero_grad`. The batches are synthetic with the shapes the stage's dataset windows give:

    savi            observation.images.rgb (B, clip_len, 3, S, S)
                    + observation.object_locations (B, clip_len, n, 2) in [0, 1] if SAVi is conditioned (n slots)
    world_model     observation.slots (B, history + rollout, K, D), task
    action_decoder  observation.slots (B, history, K, D), action (B, 1, 2), task

at the batch sizes of configs/<preset>/<stage>.json. Diffusion Policy and ACT (LeRobot's default sizes, no pretrained
backbone, one camera at the same image size + a 4-d state) train on their own windows (DP: 2 frames and 64 actions,
ACT: 1 frame and 100 actions) at the same batch sizes, in the same run. The models are measured in interleaved rounds
so that the load of a shared machine falls on all of them alike.

`--measure-batch NAME=N` measures NAME (a stage, "act" or "diffusion") at batch N instead and scales the time
linearly to the config's batch; the table says where it did. The paper-size SAVi (192 frames of 64 x 64 per
iteration, its decoder runs once per slot) takes minutes per iteration on two cores, hence that option.
"""

# ruff: noqa: E402 (OMP_WAIT_POLICY must be set before torch is imported)
import os

# Before torch loads OpenMP: idle OpenMP threads sleep instead of spinning. On a shared machine whose cores are all
# busy, spinning threads wait for a descheduled partner at every barrier, which made 2-thread steps 10-40x slower
# than 1-thread ones here; PASSIVE brings 2 threads back to (or below) 1 thread. Set it yourself to override.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse
import json
import statistics
import tempfile
from pathlib import Path

import torch
from bench_policy_latency import (
    ACTION_DIM,
    CONFIGS,
    IMAGE_KEY,
    INSTRUCTIONS,
    SLOTS_KEY,
    STATE_DIM,
    STATE_KEY,
    Stopwatch,
    build_act,
    build_diffusion,
    build_slotwm_stages,
    object_locations,
    paper_or_cpu_text_encoder,
    stage_sizes,
)

from lerobot_slotwm.configuration_slotwm import STAGES

BASELINES = ("act", "diffusion")


def config_batch_size(preset: str, stage: str) -> int:
    return json.loads((CONFIGS / preset / f"{stage}.json").read_text())["batch_size"]


def tasks(batch_size: int) -> list[str]:
    return [INSTRUCTIONS[index % len(INSTRUCTIONS)] for index in range(batch_size)]


def slotwm_batch(policy, batch_size: int) -> dict:
    config = policy.config
    num_slots, slot_dim = config.slots_shape
    if config.stage == "savi":
        size, clip_len = config.savi.image_size, config.savi.clip_len
        return {
            IMAGE_KEY: torch.rand(batch_size, clip_len, 3, size, size),
            **object_locations(config.savi, batch_size, clip_len),
        }
    frames = config.world_model.history + (config.world_model.rollout if config.stage == "world_model" else 0)
    batch = {SLOTS_KEY: torch.randn(batch_size, frames, num_slots, slot_dim), "task": tasks(batch_size)}
    if config.stage == "action_decoder":
        batch["action"] = torch.randn(batch_size, 1, ACTION_DIM)
    return batch


def baseline_batch(policy, batch_size: int, image_size: int) -> dict:
    """A training window of DP (n_obs_steps frames, horizon actions) or ACT (one frame, chunk_size actions)."""
    config = policy.config
    if policy.name == "diffusion":
        frames, actions = config.n_obs_steps, config.horizon
        images = torch.rand(batch_size, frames, 3, image_size, image_size)
        state = torch.rand(batch_size, frames, STATE_DIM)
    else:
        actions = config.chunk_size
        images = torch.rand(batch_size, 3, image_size, image_size)
        state = torch.rand(batch_size, STATE_DIM)
    return {
        IMAGE_KEY: images,
        STATE_KEY: state,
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

    def __call__(self) -> dict[str, float]:
        times, stopwatch = {}, Stopwatch()
        self.policy.train()
        loss, _ = self.policy.forward(dict(self.batch))
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.policy.parameters(), self.grad_clip_norm)
        self.optimizer.step()
        self.optimizer.zero_grad()
        stopwatch.lap(times, "iteration")
        return times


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


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--presets", nargs="+", default=["cpu"], choices=["paper", "cpu"])
    parser.add_argument("--stages", nargs="+", default=list(STAGES), choices=list(STAGES))
    parser.add_argument("--baselines", nargs="*", default=list(BASELINES), choices=list(BASELINES))
    parser.add_argument("--iterations", type=int, default=3, help="timed iterations per model (after one warm-up)")
    parser.add_argument("--measure-batch", nargs="*", default=[], metavar="NAME=N")
    parser.add_argument(
        "--paper-text-encoder", default=None, help="a local T5-base folder (default: random T5-base-sized)"
    )
    parser.add_argument("--json", type=Path, default=None, help="write all samples here")
    args = parser.parse_args()
    try:
        measure_batch = parse_measure_batch(args.measure_batch)
    except argparse.ArgumentTypeError as error:
        parser.error(str(error))
    torch.set_num_threads(args.threads)
    threads, wait_policy = torch.get_num_threads(), os.environ["OMP_WAIT_POLICY"]
    print(f"torch {torch.__version__}, {threads} threads, OMP_WAIT_POLICY={wait_policy}", flush=True)

    # (label, config batch, measured batch, iteration)
    candidates = []
    with tempfile.TemporaryDirectory(prefix="slotwm_train_step_") as tmp:
        image_sizes, batch_sizes = set(), set()
        for preset in args.presets:
            workdir = Path(tmp) / preset
            text_encoder = paper_or_cpu_text_encoder(preset, workdir, args.paper_text_encoder)
            policies = build_slotwm_stages(stage_sizes(preset), text_encoder, workdir)
            for stage in args.stages:
                policy, batch_size = policies[stage], config_batch_size(preset, stage)
                measured = min(batch_size, measure_batch.get(stage, batch_size))
                label = f"slotwm-{preset} {stage}"
                candidates.append(
                    (label, batch_size, measured, TrainingIteration(policy, slotwm_batch(policy, measured)))
                )
                image_sizes.add(policy.config.savi.image_size)
                batch_sizes.add(batch_size)
        if len(image_sizes) != 1:
            raise ValueError(
                f"--presets {args.presets} use different image sizes {sorted(image_sizes)}; run them apart"
            )
        image_size = image_sizes.pop()
        builders = {"act": build_act, "diffusion": build_diffusion}
        for name in args.baselines:
            policy = builders[name](image_size)
            for batch_size in sorted(batch_sizes):
                measured = min(batch_size, measure_batch.get(name, batch_size))
                batch = baseline_batch(policy, measured, image_size)
                candidates.append((name, batch_size, measured, TrainingIteration(policy, batch)))

        samples = {index: [] for index in range(len(candidates))}
        for round_index in range(args.iterations + 1):  # round 0 is the warm-up
            for index, (label, _, measured, iteration) in enumerate(candidates):
                times = iteration()
                if round_index > 0:
                    samples[index].append(times)
                print(f"  round {round_index}: {label} batch {measured}: {times['iteration'] / 1000:.2f} s", flush=True)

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
        at_config = f"{ours[0]:.2f}; {ours[1]:.2f}"
        if measured != batch_size:
            at_config += f" (x{batch_size / measured:g}, linear estimate)"
        ratios = []
        for baseline in ("diffusion", "act"):
            reference = medians.get((baseline, batch_size))
            is_baseline = label in BASELINES
            ratios.append(
                ""
                if reference is None or is_baseline
                else f"{reference[0] / ours[0]:.2f}x; {reference[1] / ours[1]:.2f}x"
            )
        print(
            f"| {label} | {batch_size} | {measured} | {statistics.median(wall):.2f} | {max(wall):.2f} "
            f"| {statistics.median(cpu):.2f} | {at_config} | {ratios[0]} | {ratios[1]} |"
        )


if __name__ == "__main__":
    main()
