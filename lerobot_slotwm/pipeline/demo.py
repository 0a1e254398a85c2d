"""`make demo` / `slotwm-demo`: the whole job, small, on embedded defaults, through the same commands a user types.

1. the scripted oracle on every task family (success table), 2. oracle demos -> LeRobotDataset, 3. the SAVi: the one
`make recipe` trains, shipped in the package (or, with --savi-steps, one trained here on the demos, after the empty
scene its static slot draws is estimated from their frames), 4. extract-slots, 5. the world model, 6. the action
decoder, 7. lerobot-eval in the simulator.
Everything goes to `outputs/demo/` (or --out); a step whose result exists is skipped, so an interrupted demo
continues where it stopped. The sizes are configs/cpu/'s with fewer demos and steps than the recipe's; the demos'
action noise and the decoder are the recipe's, so the success rate it prints is a small version of the recipe's.
"""

import argparse
import json
import time
from pathlib import Path

from lerobot_slotwm.pipeline.commands import (
    CPU_CONFIGS,
    PACKAGED_SAVI,
    RECIPE_ACTION_NOISE,
    RECIPE_DECODER_FLAGS,
    background_command,
    collect_command,
    config_value,
    dataset_flags,
    draws_the_empty_scene,
    eval_command,
    extract_slots_command,
    object_locations_env_flags,
    train_command,
)
from lerobot_slotwm.pipeline.progress import StageClock
from lerobot_slotwm.sim.oracle import measure_oracle
from lerobot_slotwm.sim.tasks import FAMILIES

# Seconds each stage took on a quiet 2-core host at the sizes of MEASURED_AT (the defaults; SAVi's training and its
# picture from a run with --savi-steps 1200 on 300 demos), the estimate's starting point; a stage's expected cost
# scales with its amount of work (demos, steps, episodes) above each command's start-up.
QUIET_HOST_SECONDS = {
    "1. oracle": 20, "2. collect": 128, "3. the empty scene": 12, "3. train SAVi": 597, "4. extract slots": 95,
    "5. train the world model": 47, "6. train the action decoder": 325, "7. lerobot-eval": 169,
}  # fmt: skip
MEASURED_AT = {
    "oracle_episodes": 10, "demos": 500, "savi_steps": 1200, "world_model_steps": 30, "action_decoder_steps": 5000,
    "eval_episodes": 50,
}  # fmt: skip
# Chosen to fit 20 minutes on a 2-core host (13 min quiet, 21.5 beside `make recipe`): with a SAVi trained here in
# those minutes (1,200 steps on 300 demos) the decoder succeeded in 0-15 % of 20 episodes; the shipped SAVi leaves
# them to more demos and decoder steps (30.0 % of the 50 episodes, 22.5 % of 200).
# The decoder reads no rollout, so the world model's few steps only show that its stage trains.
DEFAULTS = {
    "oracle_episodes": 10, "demos": 500, "savi_steps": 0, "world_model_steps": 30, "action_decoder_steps": 5000,
    "eval_episodes": 50,
}  # fmt: skip

# What a command costs before its work starts (the interpreter, torch and LeRobot imports): not scaled with the work.
COMMAND_START_SECONDS = 15


def expected_seconds(args: argparse.Namespace, draws_empty_scene: bool) -> dict[str, float]:
    """The stages this demo runs, each with its expected seconds on a quiet host."""

    def scaled(stage: str, option: str) -> float:
        work = QUIET_HOST_SECONDS[stage] - COMMAND_START_SECONDS
        return COMMAND_START_SECONDS + work * getattr(args, option) / MEASURED_AT[option]

    expected = {  # the oracle runs in this process: no command start-up
        "1. oracle": QUIET_HOST_SECONDS["1. oracle"] * args.oracle_episodes / MEASURED_AT["oracle_episodes"],
        "2. collect": scaled("2. collect", "demos"),
        "3. the empty scene": QUIET_HOST_SECONDS["3. the empty scene"],
        "3. train SAVi": scaled("3. train SAVi", "savi_steps"),
        "4. extract slots": scaled("4. extract slots", "demos"),
        "5. train the world model": scaled("5. train the world model", "world_model_steps"),
        "6. train the action decoder": scaled("6. train the action decoder", "action_decoder_steps"),
        "7. lerobot-eval": scaled("7. lerobot-eval", "eval_episodes"),
    }
    if not args.savi_steps:  # the shipped SAVi: nothing to train, no picture to estimate
        del expected["3. train SAVi"], expected["3. the empty scene"]
    elif not draws_empty_scene:
        del expected["3. the empty scene"]
    return expected


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("outputs/demo"), help="folder for everything")
    parser.add_argument(
        "--oracle-episodes", type=int, default=DEFAULTS["oracle_episodes"], help="oracle episodes per task family"
    )
    parser.add_argument("--demos", type=int, default=DEFAULTS["demos"], help="oracle block2block demos to train on")
    parser.add_argument(
        "--savi-steps", type=int, default=DEFAULTS["savi_steps"],
        help="0: the SAVi that `make recipe` trains (6,000 steps on 2,000 demos), shipped in the package; N > 0: "
        "train one here on the demos for N steps (about 0.5 s a step on 2 cores)",
    )  # fmt: skip
    parser.add_argument("--world-model-steps", type=int, default=DEFAULTS["world_model_steps"])
    parser.add_argument("--action-decoder-steps", type=int, default=DEFAULTS["action_decoder_steps"])
    parser.add_argument("--eval-episodes", type=int, default=DEFAULTS["eval_episodes"])
    args = parser.parse_args(argv)
    for option in DEFAULTS:
        least = 0 if option == "savi_steps" else 1
        if getattr(args, option) < least:
            parser.error(f"--{option.replace('_', '-')} must be at least {least}, got {getattr(args, option)}")
    return args


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    out = args.out
    draws_empty_scene = draws_the_empty_scene([])
    clock = StageClock(expected_seconds(args, draws_empty_scene))

    print(f"[demo] 1. the scripted oracle, {args.oracle_episodes} seeded episodes per family, 4 blocks")
    print("| family | success | mean steps |\n|---|---|---|")
    start = time.monotonic()
    for family in FAMILIES:
        results = measure_oracle(family, "4", episodes=args.oracle_episodes, seed=0)
        rate = sum(success for success, _ in results) / len(results)
        steps = sum(steps for _, steps in results) / len(results)
        print(f"| {family} | {100 * rate:.0f}% | {steps:.0f} |", flush=True)
    clock.record("1. oracle", time.monotonic() - start)

    def train(stage: str, dataset: Path, repo_id: str, steps: int, *extra: str) -> list[str]:
        return train_command(
            out / stage, CPU_CONFIGS / f"{stage}.json", *dataset_flags(dataset, repo_id),
            f"--steps={steps}", f"--save_freq={steps}", "--log_freq=25", *extra,
        )  # fmt: skip

    demos, slots = out / "data" / "demos", out / "data" / "slots"
    collect = collect_command(demos, "local/demo_demos", args.demos, RECIPE_ACTION_NOISE)
    clock.run("2. collect", demos, collect)
    if args.savi_steps:
        background = []
        if draws_empty_scene:
            picture = out / "data" / "background.png"
            clock.run("3. the empty scene", picture, background_command(picture, demos, "local/demo_demos", []))
            background = [f"--policy.background_image={picture}"]
        savi = out / "savi" / "checkpoints" / "last" / "pretrained_model"
        clock.run("3. train SAVi", savi, train("savi", demos, "local/demo_demos", args.savi_steps, *background))
    else:
        savi = PACKAGED_SAVI
        print(f"[demo] 3. SAVi: the one `make recipe` trains, shipped in the package ({savi})", flush=True)
    clock.run(
        "4. extract slots", slots, extract_slots_command(savi, demos, "local/demo_demos", slots, "local/demo_slots")
    )
    world_model = out / "world_model" / "checkpoints" / "last" / "pretrained_model"
    clock.run("5. train the world model", world_model, train(
        "world_model", slots, "local/demo_slots", args.world_model_steps, f"--policy.init_from={savi}"
    ))  # fmt: skip
    policy = out / "action_decoder" / "checkpoints" / "last" / "pretrained_model"
    clock.run("6. train the action decoder", policy, train(
        "action_decoder", slots, "local/demo_slots", args.action_decoder_steps,
        f"--policy.init_from={world_model}", *RECIPE_DECODER_FLAGS,
    ))  # fmt: skip
    eval_dir = out / "eval"
    clock.run("7. lerobot-eval", eval_dir / "eval_info.json", eval_command(
        policy, eval_dir, args.eval_episodes, 2, "--env.task=block2block", "--env.blocks=4",
        *object_locations_env_flags([]),
    ))  # fmt: skip
    overall = json.loads((eval_dir / "eval_info.json").read_text())["overall"]
    recipe_steps = "/".join(str(config_value(stage, "steps")) for stage in ("savi", "world_model", "action_decoder"))
    savi_steps = args.savi_steps or "shipped"
    print(
        f"[demo] slotwm on block2block, 4 blocks: {overall['pc_success']:.1f}% success at 0.05 over "
        f"{overall['n_episodes']} episodes (SAVi/world model/decoder steps {savi_steps}/{args.world_model_steps}/"
        f"{args.action_decoder_steps} on {args.demos} demos; configs/cpu/'s are {recipe_steps} on 2,000)"
    )


if __name__ == "__main__":
    main()
