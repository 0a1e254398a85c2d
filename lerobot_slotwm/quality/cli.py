"""`slotwm-quality`: score trained checkpoints on held-out simulator episodes, in numbers and pictures.

    slotwm-quality savi --checkpoint CKPT --out DIR           # slot segmentation: FG-ARI, mBO; reconstruction
    slotwm-quality world-model --checkpoint CKPT --out DIR    # imagined futures: PSNR, SSIM, slot MSE per step, and
                                                              # whether they follow the instruction
    slotwm-quality latency --policy CKPT [--policy CKPT2] --out FILE   # select_action ms, as lerobot-eval calls it

CKPT is a `pretrained_model` folder of any stage for `savi`, of the world_model or action_decoder stage for
`world-model`. The episodes are new oracle episodes from `--seed` on (default far from `slotwm-data collect`'s 0).
"""

import argparse
import sys
from pathlib import Path

import torch

from lerobot_slotwm.quality.episodes import DEFAULT_HELD_OUT_SEED
from lerobot_slotwm.quality.imagination import DEFAULT_MOVING_START_FRAME, START_KINDS, imagination_report
from lerobot_slotwm.quality.outputs import staged_folder
from lerobot_slotwm.quality.savi_report import savi_report
from lerobot_slotwm.sim.blocks import BLOCK_SETS
from lerobot_slotwm.sim.tasks import FAMILIES


def _add_common_arguments(parser: argparse.ArgumentParser, default_episodes: int) -> None:
    parser.add_argument("--checkpoint", required=True, help="slotwm checkpoint folder (.../pretrained_model) or hub id")
    parser.add_argument("--out", type=Path, required=True, help="folder for metrics.json and the pictures")
    parser.add_argument("--overwrite", action="store_true", help="replace the report's own files in --out")
    parser.add_argument("--episodes", type=int, default=default_episodes, help="held-out episodes to score")
    parser.add_argument(
        "--seed",
        type=int,
        default=DEFAULT_HELD_OUT_SEED,
        help="seed of the first episode (then +1 each); far from collect's default 0 so the scenes are unseen",
    )
    parser.add_argument("--task", default="block2block", choices=FAMILIES, help="task family")
    parser.add_argument("--blocks", default="4", choices=list(BLOCK_SETS), help="block set")
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu", help="torch device")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="slotwm-quality", description="Score trained slotwm checkpoints on held-out simulator episodes."
    )
    subcommands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    savi = subcommands.add_parser("savi", help="how well SAVi's slots segment the objects (FG-ARI, mBO)")
    _add_common_arguments(savi, default_episodes=10)
    savi.add_argument("--frames", type=int, default=100, help="frames per episode SAVi runs over")
    savi.add_argument("--picture-rows", type=int, default=6, help="frames shown in slots.png")
    savi.set_defaults(run=_run_savi)

    world_model = subcommands.add_parser(
        "world-model", help="the world model's imagined futures (PSNR, SSIM; instruction following)"
    )
    _add_common_arguments(world_model, default_episodes=10)
    world_model.add_argument("--steps", type=int, default=None, help="rollout steps (default: the trained rollout)")
    world_model.add_argument("--start-frame", type=int, default=0, help="first history frame in each episode")
    world_model.add_argument(
        "--moving-start-frame",
        type=int,
        default=DEFAULT_MOVING_START_FRAME,
        help="first history frame of the mid-episode start that instruction following is also scored from "
        "(the other start is frame 0 repeated)",
    )
    world_model.add_argument(
        "--text-encoder", default=None, help="local folder of the checkpoint's text encoder (default: its name)"
    )
    world_model.add_argument("--picture-episodes", type=int, default=3, help="episodes shown in the pictures")
    world_model.set_defaults(run=_run_world_model)

    latency = subcommands.add_parser("latency", help="milliseconds per select_action of trained policies")
    latency.add_argument(
        "--policy", type=Path, action="append", required=True, help="a pretrained_model folder (any LeRobot policy)"
    )
    latency.add_argument("--out", type=Path, required=True, help="JSON file: one summary per --policy")
    latency.add_argument("--rounds", type=int, default=5, help="timed rounds per policy, after one warm-up round")
    latency.add_argument("--calls-per-round", type=int, default=8, help="calls per round, rounded up to whole chunks")
    latency.add_argument("--seed", type=int, default=0, help="seed of the episode whose first observation is used")
    latency.set_defaults(run=_run_latency)
    return parser


def _run_savi(args) -> str:
    with staged_folder(args.out, args.overwrite) as folder:
        metrics = savi_report(
            args.checkpoint, folder, args.episodes, args.seed, args.task, args.blocks, args.frames,
            args.picture_rows, args.device,
        )  # fmt: skip
    return (
        f"FG-ARI {metrics['fg_ari']:.3f} (per frame {metrics['fg_ari_per_frame']:.3f}), mBO {metrics['mbo']:.3f}, "
        f"reconstruction PSNR {metrics['psnr']:.2f} dB over {args.episodes} episodes"
    )


def _run_world_model(args) -> str:
    with staged_folder(args.out, args.overwrite) as folder:
        metrics = imagination_report(
            args.checkpoint, folder, args.episodes, args.seed, args.task, args.blocks, args.steps, args.start_frame,
            args.text_encoder, args.picture_episodes, args.device, moving_start_frame=args.moving_start_frame,
        )  # fmt: skip
    prediction, copy_last = metrics["mean"]["prediction"], metrics["mean"]["copy_last_frame"]
    return (
        f"over {metrics['steps']} steps: PSNR {prediction['psnr']:.2f} dB (nothing-moves baseline "
        f"{copy_last['psnr']:.2f}), SSIM {prediction['ssim']:.3f}, slot MSE {prediction['slot_mse']:.4f} "
        f"(baseline {copy_last['slot_mse']:.4f})\n" + _instruction_following_line(metrics["instruction_following"])
    )


def _run_latency(args) -> str:
    from lerobot.utils.import_utils import register_third_party_plugins

    from lerobot_slotwm.quality import latency
    from lerobot_slotwm.quality.outputs import write_json

    for flag in ("rounds", "calls_per_round"):
        if getattr(args, flag) < 1:
            raise ValueError(f"--{flag.replace('_', '-')} must be at least 1, got {getattr(args, flag)}")
    for path in args.policy:
        if not (path / "config.json").is_file():
            raise ValueError(f"--policy {path} has no config.json: pass a .../pretrained_model folder")
    register_third_party_plugins()  # LeRobot's other policy types' configs, as a lerobot command registers them
    callers = [(str(path), latency.EvalPolicy.from_pretrained(path)) for path in args.policy]
    summaries = latency.measure(callers, args.rounds, args.calls_per_round, args.seed)
    latency.print_table(summaries)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    partial = args.out.with_name(args.out.name + ".partial")  # the file appears whole or not at all
    write_json(partial, summaries)
    partial.replace(args.out)
    return "; ".join(f"{s['policy']}: {s['wall_ms_mean']:.1f} ms per env step" for s in summaries)


def _instruction_following_line(following: dict) -> str:
    """Per start: slot error true / counterfactual, the gain in units of copying's error, the motion change."""
    parts = []
    for kind in START_KINDS:
        scores = following[kind]
        part = (
            f"{kind.replace('_', ' ')} {scores['ratio_true_to_counterfactual']:.3f} "
            f"(95 % {scores['ratio_interval_95'][0]:.3f}-{scores['ratio_interval_95'][1]:.3f}), gain "
            f"{scores['instruction_gain']:+.3f}, motion change {scores['motion_change']:.1%}"
        )
        if "real_motion_change" in scores:  # the same change in the real future, oracle under either instruction
            part += (
                f" (real: {scores['real_motion_change']:.1%}; imagined / real change "
                f"{scores['imagined_to_real_instruction_change']:.2f})"
            )
        moved = scores["most_moved_block"]
        if moved is not None and moved["episodes_with_block_motion"]:
            part += (
                f", most-moved block right in {moved['true']['is_real_most_moved']:.0%} of "
                f"{moved['episodes_with_block_motion']} episodes with block motion"
            )
        parts.append(part)
    return (
        "instruction following (slot error true/counterfactual, gain = (counterfactual - true) / copying's error): "
        + "; ".join(parts)
    )


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        summary = args.run(args)
    except (ValueError, OSError) as error:  # bad input: the message says which flag or file
        print(f"slotwm-quality {args.command}: error: {error}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"slotwm-quality {args.command}: interrupted; nothing was written to {args.out}", file=sys.stderr)
        return 130
    print(f"{summary}\nwrote {args.out}")
    return 0
