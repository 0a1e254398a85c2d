"""Measure the scripted oracle's success rate and episode length per task family and block set.

Episode i of every (family, block set) uses seed `--seed + i`; the numbers are the same for any
`--workers`. The episodes render tiny images: the oracle never looks at the camera.

    python benchmarks/oracle_success.py --episodes 100 --workers 2 --out outputs/oracle_success.md
"""

import argparse
import multiprocessing
import os
import sys
import tempfile
import time
from pathlib import Path

from tqdm import tqdm

from lerobot_slotwm.sim.blocks import BLOCK_SETS
from lerobot_slotwm.sim.oracle import measure_oracle
from lerobot_slotwm.sim.tasks import FAMILIES

# Work is handed to the workers in chunks of consecutive seeds (one env per chunk).
CHUNK_SIZE = 10


def run_chunk(job: tuple[str, str, int, int, int]) -> tuple[str, str, list[tuple[bool, int]]]:
    family, block_set, first_seed, episodes, max_steps = job
    return family, block_set, measure_oracle(family, block_set, episodes, seed=first_seed, max_steps=max_steps)


def markdown_table(results: dict[tuple[str, str], list[tuple[bool, int]]], families, block_sets) -> str:
    columns = ("success", "mean steps (successes)", "mean steps (all)")
    header = (
        "| family | "
        + " | ".join(f"{block_set} blocks: {column}" for block_set in block_sets for column in columns)
        + " |"
    )
    rows = [header, "|---|" + "---|" * len(columns) * len(block_sets)]
    for family in families:
        cells = []
        for block_set in block_sets:
            episodes = results[family, block_set]
            success_steps = [steps for success, steps in episodes if success]
            rate = len(success_steps) / len(episodes)
            mean_success_steps = f"{sum(success_steps) / len(success_steps):.1f}" if success_steps else "-"
            mean_steps = sum(steps for _, steps in episodes) / len(episodes)
            cells += [
                f"{len(success_steps)}/{len(episodes)} ({100 * rate:.0f}%)",
                mean_success_steps,
                f"{mean_steps:.1f}",
            ]
        rows.append(f"| {family} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def write_atomically(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.NamedTemporaryFile("w", dir=path.parent, delete=False, suffix=".tmp") as handle:
        handle.write(text)
    os.replace(handle.name, path)


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=100, help="seeded episodes per family and block set")
    parser.add_argument("--workers", type=int, default=1, help="parallel processes")
    parser.add_argument("--families", nargs="+", default=list(FAMILIES), help=f"any of {', '.join(FAMILIES)}")
    parser.add_argument("--blocks", nargs="+", default=["4", "8"], help=f"block sets, any of {', '.join(BLOCK_SETS)}")
    parser.add_argument("--max-steps", type=int, default=200, help="episode step limit")
    parser.add_argument("--seed", type=int, default=0, help="seed of the first episode")
    parser.add_argument("--out", type=Path, default=None, help="also write the markdown table to this file")
    args = parser.parse_args(argv)
    for flag, values, valid in (("--families", args.families, FAMILIES), ("--blocks", args.blocks, BLOCK_SETS)):
        unknown = [value for value in values if value not in valid]
        if unknown:
            parser.error(f"{flag}: unknown {unknown}; valid values: {', '.join(valid)}")
    for flag, value in (("--episodes", args.episodes), ("--workers", args.workers), ("--max-steps", args.max_steps)):
        if value < 1:
            parser.error(f"{flag} must be at least 1, got {value}")
    return args


def main(argv=None) -> None:
    args = parse_args(argv)
    jobs = [
        (family, block_set, first_seed, min(CHUNK_SIZE, args.seed + args.episodes - first_seed), args.max_steps)
        for block_set in args.blocks
        for family in args.families
        for first_seed in range(args.seed, args.seed + args.episodes, CHUNK_SIZE)
    ]
    results: dict[tuple[str, str], list[tuple[bool, int]]] = {
        (family, block_set): [] for family in args.families for block_set in args.blocks
    }
    started = time.perf_counter()
    total = args.episodes * len(args.families) * len(args.blocks)
    with (
        multiprocessing.get_context("spawn").Pool(args.workers) as pool,
        tqdm(total=total, desc="oracle episodes") as bar,
    ):
        for family, block_set, chunk_results in pool.imap_unordered(run_chunk, jobs):
            results[family, block_set].extend(chunk_results)
            bar.update(len(chunk_results))
    minutes = (time.perf_counter() - started) / 60

    command = "python benchmarks/oracle_success.py " + " ".join(sys.argv[1:] if argv is None else argv)
    report = (
        f"Scripted oracle, {args.episodes} seeded episodes per cell "
        f"(seeds {args.seed}..{args.seed + args.episodes - 1}), "
        f"at most {args.max_steps} steps ('all' counts a failed episode at the step limit).\n"
        f"Command: `{command}` ({minutes:.1f} min, {args.workers} workers)\n\n"
        + markdown_table(results, args.families, args.blocks)
        + "\n"
    )
    print(report)
    if args.out is not None:
        write_atomically(args.out, report)


if __name__ == "__main__":
    main()
