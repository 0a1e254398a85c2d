"""Does a second torch thread pay for the recipe's SAVi stages on 2 cores? `make recipe` trains with 1 thread.

One process, the two thread counts alternating round by round (so the machine's load falls on both alike): one
lerobot-train iteration (bench_train_step.TrainingIteration) of configs/cpu/'s SAVi at its batch of 8 clips, for the
first stage's 3-frame clips and the fine-tune's 8-frame clips, on synthetic frames. Prints the median wall and CPU
seconds per iteration and each thread count's wall ratio to the first's.

    OMP_WAIT_POLICY=PASSIVE python benchmarks/cpu_recipe/session13/threads.py --rounds 10
"""

# ruff: noqa: E402 (OMP_WAIT_POLICY must be set before torch is imported)
import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse
import dataclasses
import statistics
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from bench_policy_latency import slotwm_config, stage_sizes
from bench_train_step import TrainingIteration, config_batch_size, slotwm_batch

from lerobot_slotwm.modeling_slotwm import SlotWMPolicy

CLIP_LENGTHS = {"savi (3-frame clips)": 3, "fine-tune (8-frame clips)": 8}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=10, help="timed rounds per thread count (after a warm-up)")
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    args = parser.parse_args()
    savi, world_model, action_decoder, text_encoder = stage_sizes("cpu")
    batch_size = config_batch_size("cpu", "savi")
    iterations = {}
    for name, clip_len in CLIP_LENGTHS.items():
        sizes = (dataclasses.replace(savi, clip_len=clip_len), world_model, action_decoder, text_encoder)
        policy = SlotWMPolicy(slotwm_config("savi", sizes, text_encoder))
        iterations[name] = TrainingIteration(policy, slotwm_batch(policy, batch_size))
    samples = {(name, threads): [] for name in iterations for threads in args.threads}
    for round_index in range(args.rounds + 1):  # round 0 is the warm-up
        for threads in args.threads:
            torch.set_num_threads(threads)
            for name, iteration in iterations.items():
                times = iteration()
                if round_index:
                    samples[(name, threads)].append(times)
                print(f"round {round_index}: {name}, {threads} threads: {times['iteration'] / 1000:.3f} s", flush=True)
    print(f"\nbatch {batch_size} clips, {torch.__version__}, OMP_WAIT_POLICY={os.environ['OMP_WAIT_POLICY']}")
    reference = args.threads[0]
    print(f"| stage | threads | wall median s/iter | CPU median s/iter | wall, {reference} thread(s) / this |")
    print("|---|---|---|---|---|")
    for name in iterations:
        walls = {t: statistics.median(s["iteration"] for s in samples[(name, t)]) / 1000 for t in args.threads}
        for threads in args.threads:
            cpu = statistics.median(s["iteration cpu"] for s in samples[(name, threads)]) / 1000
            ratio = walls[reference] / walls[threads]
            print(f"| {name} | {threads} | {walls[threads]:.3f} | {cpu:.3f} | {ratio:.2f}x |")


if __name__ == "__main__":
    main()
