"""`make demo`: the whole job, small, on embedded defaults, through the same commands a user types.

1. the scripted oracle on every task family (success table), 2. oracle demos -> LeRobotDataset, 3. SAVi with
lerobot-train, 4. extract-slots, 5. the world model, 6. the action decoder, 7. lerobot-eval in the simulator.
Everything goes to `outputs/demo/` (or --out); a step whose result exists is skipped, so an interrupted demo
continues where it stopped. The sizes are configs/cpu/'s with few steps: the success rate it prints is real, but
this is a smoke run of the pipeline, not the recipe (that is `configs/cpu/` with its full step counts).
"""

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

from lerobot_slotwm.sim.oracle import measure_oracle
from lerobot_slotwm.sim.tasks import FAMILIES

CONFIGS = Path(__file__).resolve().parents[1] / "configs" / "cpu"
BIN = Path(sys.executable).parent
IMAGE_SIZE = 64


def run_step(name: str, done: Path, command: list[str]) -> None:
    """Run one pipeline command unless its output `done` exists; a failed step leaves no `done` behind."""
    if done.exists():
        print(f"[demo] {name}: already done ({done})")
        return
    print(f"[demo] {name}: {' '.join(command)}", flush=True)
    start = time.monotonic()
    subprocess.run(command, check=True)
    print(f"[demo] {name}: {time.monotonic() - start:.0f} s", flush=True)


def train_command(stage: str, dataset: Path, repo_id: str, output: Path, steps: int, *extra: str) -> list[str]:
    if output.exists() and not (output / "checkpoints" / "last").exists():
        shutil.rmtree(output)  # an interrupted run without a checkpoint: lerobot-train refuses an existing folder
    return [
        str(BIN / "lerobot-train"), f"--config_path={CONFIGS / f'{stage}.json'}", f"--dataset.repo_id={repo_id}",
        f"--dataset.root={dataset}", f"--output_dir={output}", f"--steps={steps}", f"--save_freq={steps}",
        "--log_freq=25", *extra,
    ]  # fmt: skip


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("outputs/demo"))
    parser.add_argument("--oracle-episodes", type=int, default=10, help="Oracle episodes per task family.")
    parser.add_argument("--demos", type=int, default=40, help="Oracle block2block demos to train on.")
    parser.add_argument("--savi-steps", type=int, default=60)
    parser.add_argument("--world-model-steps", type=int, default=200)
    parser.add_argument("--action-decoder-steps", type=int, default=200)
    parser.add_argument("--eval-episodes", type=int, default=10)
    args = parser.parse_args(argv)
    out = args.out

    print(f"[demo] 1. the scripted oracle, {args.oracle_episodes} seeded episodes per family, 4 blocks")
    print("| family | success | mean steps |\n|---|---|---|")
    for family in FAMILIES:
        results = measure_oracle(family, "4", episodes=args.oracle_episodes, seed=0)
        rate = sum(success for success, _ in results) / len(results)
        steps = sum(steps for _, steps in results) / len(results)
        print(f"| {family} | {100 * rate:.0f}% | {steps:.0f} |", flush=True)

    demos, slots = out / "data" / "demos", out / "data" / "slots"
    run_step("2. collect", demos, [
        str(BIN / "slotwm-data"), "collect", "--task=block2block", "--blocks=4", f"--episodes={args.demos}",
        "--image-size", str(IMAGE_SIZE), str(IMAGE_SIZE), "--storage=image", "--workers=2",
        "--repo-id=local/demo_demos", f"--root={demos}", "--resume",
    ])  # fmt: skip
    savi = out / "savi" / "checkpoints" / "last" / "pretrained_model"
    run_step("3. train SAVi", savi, train_command("savi", demos, "local/demo_demos", out / "savi", args.savi_steps))
    run_step("4. extract slots", slots, [
        str(BIN / "slotwm-data"), "extract-slots", f"--savi={savi}", "--dataset-repo-id=local/demo_demos",
        f"--dataset-root={demos}", "--repo-id=local/demo_slots", f"--root={slots}", "--resume",
    ])  # fmt: skip
    world_model = out / "world_model" / "checkpoints" / "last" / "pretrained_model"
    run_step("5. train the world model", world_model, train_command(
        "world_model", slots, "local/demo_slots", out / "world_model", args.world_model_steps,
        f"--policy.init_from={savi}",
    ))  # fmt: skip
    policy = out / "action_decoder" / "checkpoints" / "last" / "pretrained_model"
    run_step("6. train the action decoder", policy, train_command(
        "action_decoder", slots, "local/demo_slots", out / "action_decoder", args.action_decoder_steps,
        f"--policy.init_from={world_model}",
    ))  # fmt: skip
    eval_dir = out / "eval"
    run_step("7. lerobot-eval", eval_dir / "eval_info.json", [
        str(BIN / "lerobot-eval"), f"--policy.path={policy}", "--env.type=language_table", "--env.task=block2block",
        "--env.blocks=4", f"--env.observation_height={IMAGE_SIZE}", f"--env.observation_width={IMAGE_SIZE}",
        f"--eval.n_episodes={args.eval_episodes}", "--eval.batch_size=2", "--eval.use_async_envs=false",
        f"--output_dir={eval_dir}",
    ])  # fmt: skip
    overall = json.loads((eval_dir / "eval_info.json").read_text())["overall"]
    print(
        f"[demo] slotwm on block2block, 4 blocks: {overall['pc_success']:.1f}% success at 0.05 over "
        f"{overall['n_episodes']} episodes ({args.savi_steps}/{args.world_model_steps}/{args.action_decoder_steps} "
        f"training steps: a smoke run, not the recipe)"
    )


if __name__ == "__main__":
    main()
