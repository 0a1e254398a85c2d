"""Speed and memory of `slotwm-data convert` and `collect`. Run by hand, never by the tests.

    python benchmarks/bench_dataset_tools.py convert --episodes 200 --steps 30 --storage video --workers 1
    python benchmarks/bench_dataset_tools.py collect --episodes 20 --workers 2

`convert` first writes a synthetic Language-Table TFDS folder at 360 x 640 (the released size) with the
tests' own fixture writer, then times the conversion alone. Peak memory is sampled every 50 ms over the
main process and its workers, so that a conversion whose memory grows with the input shows it.
"""

import argparse
import json
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path

import google_crc32c
import numpy as np
import psutil

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import rlds_fixture  # noqa: E402

from dataset_tools.collect import collect  # noqa: E402
from dataset_tools.convert import convert  # noqa: E402
from dataset_tools.writer import OutputTarget  # noqa: E402


class PeakMemory:
    """Samples the resident memory of this process and its children (worker processes) in a thread."""

    def __init__(self, interval_s: float = 0.05):
        self.interval_s = interval_s
        self.peak_main_mb = self.peak_total_mb = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        process = psutil.Process()
        while not self._stop.is_set():
            main = process.memory_info().rss
            children = 0
            for child in process.children(recursive=True):
                try:
                    children += child.memory_info().rss
                except psutil.NoSuchProcess:
                    pass
            self.peak_main_mb = max(self.peak_main_mb, main / 2**20)
            self.peak_total_mb = max(self.peak_total_mb, (main + children) / 2**20)
            self._stop.wait(self.interval_s)

    def __enter__(self) -> "PeakMemory":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()


def write_synthetic_source(folder: Path, episodes: int, steps: int, shards: int) -> Path:
    """A TFDS folder of `episodes` episodes of `steps` steps at 360 x 640, JPEGs of realistic size.

    One episode is drawn and written `episodes` times (drawing 360 x 640 frames costs more than
    converting them); every record is still framed, checksummed and decoded on its own.
    """
    rng = np.random.default_rng(0)
    base = rlds_fixture.make_episode(steps, 36, 64, seed=0)
    upscaled = np.kron(base.images, np.ones((1, 10, 10, 1)))
    frames = np.clip(upscaled + rng.normal(0, 6, upscaled.shape), 0, 255).astype(np.uint8)
    episode = rlds_fixture.FixtureEpisode(frames, base.actions, base.effector, base.target, base.instruction)
    return rlds_fixture.write_rlds_dataset(
        folder, {"train": [episode] * episodes}, num_shards=shards, crc=google_crc32c.value
    )


def bench_convert(args: argparse.Namespace, work: Path) -> dict:
    started = time.perf_counter()
    source = write_synthetic_source(work / "tfds", args.episodes, args.steps, args.shards)
    source_mb = sum(p.stat().st_size for p in source.iterdir()) / 2**20
    fixture_s = time.perf_counter() - started
    started = time.perf_counter()
    with PeakMemory() as memory:
        convert(
            source,
            OutputTarget("bench/convert", work / "out"),
            image_size=tuple(args.image_size) if args.image_size else None,
            use_videos=args.storage == "video",
            workers=args.workers,
        )
    seconds = time.perf_counter() - started
    output_mb = sum(p.stat().st_size for p in (work / "out").rglob("*") if p.is_file()) / 2**20
    frames = args.episodes * (args.steps - 1)
    return {
        "command": "convert",
        "episodes": args.episodes,
        "frames": frames,
        "shards": args.shards,
        "storage": args.storage,
        "image_size": args.image_size or [360, 640],
        "workers": args.workers,
        "source_mb": round(source_mb, 1),
        "fixture_s": round(fixture_s, 1),
        "seconds": round(seconds, 1),
        "episodes_per_s": round(args.episodes / seconds, 2),
        "frames_per_s": round(frames / seconds, 1),
        "peak_main_mb": round(memory.peak_main_mb),
        "peak_total_mb": round(memory.peak_total_mb),
        "output_mb": round(output_mb, 1),
    }


def bench_collect(args: argparse.Namespace, work: Path) -> dict:
    started = time.perf_counter()
    with PeakMemory() as memory:
        summary = collect(
            OutputTarget("bench/collect", work / "out"),
            episodes=args.episodes,
            image_size=tuple(args.image_size) if args.image_size else (180, 320),
            use_videos=args.storage == "video",
            workers=args.workers,
        )
    seconds = time.perf_counter() - started
    return {
        "command": "collect",
        **summary,
        "storage": args.storage,
        "workers": args.workers,
        "seconds": round(seconds, 1),
        "episodes_per_s": round(summary["episodes"] / seconds, 3),
        "peak_total_mb": round(memory.peak_total_mb),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("command", choices=("convert", "collect"))
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--steps", type=int, default=30, help="convert: steps per synthetic episode")
    parser.add_argument("--shards", type=int, default=8, help="convert: shards of the synthetic source")
    parser.add_argument("--storage", choices=("video", "image"), default="video")
    parser.add_argument("--image-size", type=int, nargs=2, default=None)
    parser.add_argument("--workers", type=int, default=1)
    args = parser.parse_args()

    import torch

    torch.set_num_threads(1)
    work = Path(tempfile.mkdtemp(prefix="bench_dataset_tools_"))
    try:
        result = bench_convert(args, work) if args.command == "convert" else bench_collect(args, work)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
