"""`slotwm-data`: one entry point for the dataset tools, one subcommand per module.

Each subcommand module exposes `register(subcommands)`, which adds its parser and sets `run`; adding a
subcommand is adding its module to `COMMAND_MODULES`.
"""

import argparse
import logging
import sys

from . import background, collect, convert, empty_scene, extract_slots, imagine
from .writer import OutputInUseError

COMMAND_MODULES = (convert, collect, background, empty_scene, extract_slots, imagine)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="slotwm-data", description="Language-Table data for LeRobot.")
    subcommands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in COMMAND_MODULES:
        module.register(subcommands)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(message)s")
    try:
        args.run(args)
    except (
        ValueError,
        FileExistsError,
        FileNotFoundError,
        OutputInUseError,
    ) as e:  # bad input or a busy output: the message says what and where
        print(f"slotwm-data {args.command}: error: {e}", *_notes(e), sep="\n", file=sys.stderr)
        return 1
    except KeyboardInterrupt as e:
        print(f"slotwm-data {args.command}: interrupted.", *_notes(e), sep="\n", file=sys.stderr)
        return 130
    return 0


def _notes(error: BaseException) -> list[str]:
    """What the writer and the commands added on the way out: what was kept, how to go on."""
    return getattr(error, "__notes__", [])
