"""`background`: the empty scene estimated from a dataset's own frames, as a PNG (no simulator needed).

Language-Table's camera and light never move, and every episode puts the blocks somewhere else while the arm moves
within it, so at each pixel most frames of many episodes show the board or the floor: the per-pixel median of frames
spread over the whole dataset is the scene without blocks and arm. This is the picture a SAVi's static slot draws
(`--policy.background_image`) and the one `--policy.savi.first_slots_from_pixels` finds the objects against, for data
that no simulator rendered, such as Google's recordings.

Refused, with what to pass instead: too few episodes or frames (the blocks would stay in the picture), and frames
that mostly disagree with their median (a moving camera or changing light: there is no one empty scene).
"""

import argparse
import os
from pathlib import Path

import numpy as np
from PIL import Image
from tqdm import tqdm

from .features import IMAGE_KEY
from .source import open_source_dataset

MIN_EPISODES = 10
MIN_FRAMES = 100
# A frame agrees with the estimate at a pixel whose largest RGB difference from it is at most this (in [0, 1])...
AGREEMENT_DIFFERENCE = 0.1
# ... and a fixed camera's frames agree at this fraction of their pixels on average or more (blocks and the arm
# cover the rest: 0.92 on our simulator's demos).
MIN_AGREEMENT = 0.8
INSTEAD = (
    "pass a picture of the empty scene to --policy.background_image instead (`slotwm-data empty-scene` renders our "
    "simulator's)"
)


def agreement(frames: np.ndarray, picture: np.ndarray) -> float:
    """uint8 frames (N, H, W, 3) and picture (H, W, 3) -> the fraction of the frames' pixels that show the picture."""
    difference = np.abs(frames.astype(np.int16) - picture.astype(np.int16)).max(axis=-1) / 255
    return float((difference <= AGREEMENT_DIFFERENCE).mean())


def estimate_background(frames: np.ndarray) -> tuple[np.ndarray, float]:
    """uint8 frames (N, H, W, 3) -> the per-pixel median (H, W, 3) uint8 and the frames' agreement with it."""
    median = np.median(frames, axis=0).round().astype(np.uint8)
    return median, agreement(frames, median)


def write_background(
    repo_id: str, root: str | None, out: Path, num_frames: int = 1000, image_key: str = IMAGE_KEY
) -> float:
    """Estimate from `num_frames` frames spread evenly over the dataset and write the PNG; returns the agreement.
    An existing file is kept (FileExistsError), a half-written one never left."""
    if num_frames < MIN_FRAMES:
        raise ValueError(f"--frames must be at least {MIN_FRAMES}, got {num_frames}")
    if out.exists():
        raise FileExistsError(f"--out {out} exists; remove it first or choose another path")
    if not out.parent.is_dir():
        raise FileNotFoundError(f"--out {out}: its folder {out.parent} does not exist")
    source = open_source_dataset(repo_id, root)
    if image_key not in source.meta.features:
        raise ValueError(
            f"{source.root}: the dataset has no {image_key!r} feature (it has {sorted(source.meta.features)})"
        )
    episodes, total = source.meta.total_episodes, source.meta.total_frames
    if episodes < MIN_EPISODES or total < MIN_FRAMES:
        raise ValueError(
            f"{source.root}: {episodes} episodes of {total} frames are too few for a background estimate (it needs "
            f"at least {MIN_EPISODES} episodes and {MIN_FRAMES} frames, or the blocks stay in the picture); "
            f"record more, or {INSTEAD}"
        )
    indices = np.unique(np.linspace(0, total - 1, min(num_frames, total)).round().astype(int))
    frames = np.stack([
        (source[int(i)][image_key].movedim(0, -1).numpy() * 255).round().astype(np.uint8)
        for i in tqdm(indices, unit="frame", desc="background")
    ])  # fmt: skip
    median, agreement = estimate_background(frames)
    if agreement < MIN_AGREEMENT:
        raise ValueError(
            f"{source.root}: its frames agree with their per-pixel median at only {100 * agreement:.0f} % of their "
            f"pixels (a fixed camera's: {100 * MIN_AGREEMENT:.0f} % or more): the camera or the light seems to move, "
            f"so there is no one empty scene to estimate; {INSTEAD}"
        )
    partial = out.with_name(out.name + ".partial")
    Image.fromarray(median).save(partial, format="PNG")
    os.replace(partial, out)
    return agreement


def register(subcommands: argparse._SubParsersAction) -> None:
    parser = subcommands.add_parser(
        "background",
        help="The empty scene as the per-pixel median of a dataset's frames -> PNG.",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--dataset-repo-id", required=True, help="Repo id of the image dataset.")
    parser.add_argument("--dataset-root", default=None, help="Local folder of the dataset.")
    parser.add_argument("--out", type=Path, required=True, help="PNG file to write (must not exist).")
    parser.add_argument(
        "--frames", type=int, default=1000, help="Frames to take the median of, spread evenly (default: 1000)."
    )
    parser.add_argument("--image-key", default=IMAGE_KEY, help=f"Camera feature (default: {IMAGE_KEY}).")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> None:
    agreement = write_background(args.dataset_repo_id, args.dataset_root, args.out, args.frames, args.image_key)
    print(f"Wrote {args.out} (the frames agree with it at {100 * agreement:.1f} % of their pixels)")
