"""`empty-scene`: the simulator's camera image of the board and floor alone, as a PNG.

The camera and the light never move, so this picture is the background of every frame `collect` records at the same
size (pixel for pixel where the segmentation shows board or floor; with `--storage video` the codec's loss aside). A
SAVi with `--policy.savi.static_slot_background=true` has its static slot draw it (`--policy.background_image`).
"""

import argparse
import os
from pathlib import Path

from PIL import Image

from lerobot_slotwm.sim.scene import render_empty_scene

from .collect import DEFAULT_IMAGE_SIZE


def write_empty_scene(out: Path, height: int, width: int) -> None:
    """Render and write the PNG; an existing file is kept (FileExistsError), a half-written one never left."""
    if height < 1 or width < 1:
        raise ValueError(f"--image-size must be two positive sizes, got {height} {width}")
    if out.exists():
        raise FileExistsError(f"--out {out} exists; remove it first or choose another path")
    if not out.parent.is_dir():
        raise FileNotFoundError(f"--out {out}: its folder {out.parent} does not exist")
    partial = out.with_name(out.name + ".partial")
    Image.fromarray(render_empty_scene(height, width)).save(partial, format="PNG")
    os.replace(partial, out)


def register(subcommands: argparse._SubParsersAction) -> None:
    parser = subcommands.add_parser(
        "empty-scene",
        help="The simulator's empty board and floor (no arm, no blocks) -> PNG.",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--out", type=Path, required=True, help="PNG file to write (must not exist).")
    parser.add_argument(
        "--image-size", type=int, nargs=2, metavar=("H", "W"), default=list(DEFAULT_IMAGE_SIZE),
        help=f"Height and width, those of the frames it is the background of (default: {DEFAULT_IMAGE_SIZE[0]} "
        f"{DEFAULT_IMAGE_SIZE[1]}).",
    )  # fmt: skip
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> None:
    write_empty_scene(args.out, *args.image_size)
    print(f"Wrote {args.out}")
