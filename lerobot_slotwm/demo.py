"""`make demo`: the whole job, small, on embedded defaults, through the same commands a user types.

1. the scripted oracle on every task family (success table), 2. oracle demos -> LeRobotDataset, 3. the empty scene
its static slot draws (`slotwm-data empty-scene`), SAVi with lerobot-train, 4. extract-slots, 5. the world model,
6. the action decoder, 7. lerobot-eval in the simulator.
Everything goes to `outputs/demo/` (or --out); a step whose result exists is skipped, so an interrupted demo
continues where it stopped. The sizes are configs/cpu/'s with fewer demos and steps than the recipe's; the decoder
is the recipe's (RECIPE_DECODER_FLAGS), so the success rate it prints is a small version of the recipe's.

The command builders and `run_step` are shared with benchmarks/reproduce_table1.py (the full experiment).
"""

import argparse
import json
import shlex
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
STATIC_SLOT_BACKGROUND_FLAG = "--policy.savi.static_slot_background="
# The CPU recipe's action decoder: configs/cpu/action_decoder.json's (it reads the instruction token) with no future
# step. On a CPU the world model's rollouts added nothing measurable (README, Table 1), so the demo trains this one.
RECIPE_DECODER_FLAGS = ["--policy.action_decoder.num_future=0"]


def run_step(name: str, done: Path, command: list[str], log: Path | None = None, tag: str = "demo") -> None:
    """Run one pipeline command unless its output `done` exists; a failed step leaves no `done` behind.

    With `log`, the command's output also goes to that file (appended): LeRobot's commands log only to the terminal.
    """
    if done.exists():
        print(f"[{tag}] {name}: already done ({done})")
        return
    print(f"[{tag}] {name}: {shlex.join(command)}", flush=True)
    start = time.monotonic()
    if log is None:
        subprocess.run(command, check=True)
    else:
        _run_teed(command, log)
    print(f"[{tag}] {name}: {time.monotonic() - start:.0f} s", flush=True)


def _run_teed(command: list[str], log: Path) -> None:
    """Run `command`, copying its stdout and stderr byte for byte to the terminal and to `log`."""
    log.parent.mkdir(parents=True, exist_ok=True)
    with log.open("ab") as file, subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT) as process:
        for chunk in iter(lambda: process.stdout.read1(1 << 16), b""):
            sys.stdout.buffer.write(chunk)
            sys.stdout.buffer.flush()
            file.write(chunk)
    if process.returncode:
        raise subprocess.CalledProcessError(process.returncode, command)


def train_command(output: Path, config: Path | None, *flags: str, clear_unfinished: bool = True) -> list[str]:
    """`lerobot-train [--config_path=config] --output_dir=output flags...`.

    An interrupted run that saved a checkpoint continues from it the LeRobot way (`--resume=true` with the
    checkpoint's train_config.json; `flags` still override it); one that saved none starts over: its folder is
    deleted here (unless not `clear_unfinished`, for a dry run), since lerobot-train refuses an existing one.
    """
    checkpoint = output / "checkpoints" / "last" / "pretrained_model"
    if checkpoint.exists():
        source = ["--resume=true", f"--config_path={checkpoint / 'train_config.json'}"]
    else:
        if output.exists() and clear_unfinished:
            shutil.rmtree(output)
        source = [] if config is None else [f"--config_path={config}"]
    return [str(BIN / "lerobot-train"), *source, f"--output_dir={output}", *flags]


def dataset_flags(root: Path, repo_id: str) -> list[str]:
    return [f"--dataset.repo_id={repo_id}", f"--dataset.root={root}"]


def collect_command(root: Path, repo_id: str, episodes: int, action_noise: float = 0.0) -> list[str]:
    """Scripted-oracle block2block demos with the 4 seen blocks at IMAGE_SIZE, the data every stage trains on
    (`action_noise` > 0: executed with that much noise, the oracle's actions recorded)."""
    noise = [f"--action-noise={action_noise}"] if action_noise else []
    return [
        str(BIN / "slotwm-data"), "collect", "--task=block2block", "--blocks=4", f"--episodes={episodes}",
        "--image-size", str(IMAGE_SIZE), str(IMAGE_SIZE), "--storage=image", "--workers=2", *noise,
        f"--repo-id={repo_id}", f"--root={root}", "--resume",
    ]  # fmt: skip


def config_value(stage: str, key: str):
    """A top-level field of configs/cpu/<stage>.json."""
    return json.loads((CONFIGS / f"{stage}.json").read_text())[key]


def draws_the_empty_scene(savi_flags: list[str]) -> bool:
    """Whether configs/cpu/savi.json's SAVi, with these --policy.savi flags on top (the last one wins), has its static
    slot draw the empty scene (`savi.static_slot_background`): its training then needs the picture."""
    for flag in reversed(savi_flags):
        if flag.startswith(STATIC_SLOT_BACKGROUND_FLAG):
            return flag[len(STATIC_SLOT_BACKGROUND_FLAG) :].lower() in ("true", "1", "yes")
    return bool(json.loads((CONFIGS / "savi.json").read_text())["policy"]["savi"].get("static_slot_background"))


def empty_scene_command(out: Path) -> list[str]:
    """The simulator's board and floor alone at IMAGE_SIZE, the picture of the SAVi's static slot."""
    return [str(BIN / "slotwm-data"), "empty-scene", f"--out={out}", "--image-size", str(IMAGE_SIZE), str(IMAGE_SIZE)]


def extract_slots_command(savi: Path, demos: Path, demos_repo_id: str, slots: Path, slots_repo_id: str) -> list[str]:
    return [
        str(BIN / "slotwm-data"), "extract-slots", f"--savi={savi}", f"--dataset-repo-id={demos_repo_id}",
        f"--dataset-root={demos}", f"--repo-id={slots_repo_id}", f"--root={slots}", "--resume",
    ]  # fmt: skip


def eval_command(
    policy: Path, output: Path, episodes: int, batch_size: int, *env_flags: str, async_envs: bool = False
) -> list[str]:
    """lerobot-eval in our simulator at IMAGE_SIZE. Synchronous envs by default: starting a worker process per env
    takes seconds each on 2 cores, which only many episodes pay back (benchmarks/RESULTS_cpu_recipe.md, Session 14)."""
    return [
        str(BIN / "lerobot-eval"), f"--policy.path={policy}", "--env.type=language_table",
        f"--env.observation_height={IMAGE_SIZE}", f"--env.observation_width={IMAGE_SIZE}", *env_flags,
        f"--eval.n_episodes={episodes}", f"--eval.batch_size={batch_size}",
        f"--eval.use_async_envs={str(async_envs).lower()}", f"--output_dir={output}",
    ]  # fmt: skip


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("outputs/demo"))
    parser.add_argument("--oracle-episodes", type=int, default=10, help="Oracle episodes per task family.")
    # Chosen to fit 20 minutes on 2 CPU cores (benchmarks/RESULTS_cpu_recipe.md, Session 31): in its trials SAVi's
    # steps bought the most success (of 20 episodes: 0 % at 500 steps on 1,000 demos, 5 % at 1,000 on 500, 10 % at
    # 1,200 and 5-15 % at 1,500 on 300, which took 29 minutes on a slowed host); the decoder reads no rollout, so the
    # world model's few steps only show that its stage trains.
    parser.add_argument("--demos", type=int, default=300, help="Oracle block2block demos to train on.")
    parser.add_argument("--savi-steps", type=int, default=1200)
    parser.add_argument("--world-model-steps", type=int, default=30)
    parser.add_argument("--action-decoder-steps", type=int, default=2000)
    parser.add_argument("--eval-episodes", type=int, default=20)
    args = parser.parse_args(argv)
    out = args.out

    print(f"[demo] 1. the scripted oracle, {args.oracle_episodes} seeded episodes per family, 4 blocks")
    print("| family | success | mean steps |\n|---|---|---|")
    for family in FAMILIES:
        results = measure_oracle(family, "4", episodes=args.oracle_episodes, seed=0)
        rate = sum(success for success, _ in results) / len(results)
        steps = sum(steps for _, steps in results) / len(results)
        print(f"| {family} | {100 * rate:.0f}% | {steps:.0f} |", flush=True)

    def train(stage: str, dataset: Path, repo_id: str, steps: int, *extra: str) -> list[str]:
        return train_command(
            out / stage, CONFIGS / f"{stage}.json", *dataset_flags(dataset, repo_id),
            f"--steps={steps}", f"--save_freq={steps}", "--log_freq=25", *extra,
        )  # fmt: skip

    demos, slots = out / "data" / "demos", out / "data" / "slots"
    run_step("2. collect", demos, collect_command(demos, "local/demo_demos", args.demos))
    background = []
    if draws_the_empty_scene([]):
        empty_scene = out / "data" / "empty_scene.png"
        run_step("3. render the empty scene", empty_scene, empty_scene_command(empty_scene))
        background = [f"--policy.background_image={empty_scene}"]
    savi = out / "savi" / "checkpoints" / "last" / "pretrained_model"
    run_step("3. train SAVi", savi, train("savi", demos, "local/demo_demos", args.savi_steps, *background))
    run_step(
        "4. extract slots", slots, extract_slots_command(savi, demos, "local/demo_demos", slots, "local/demo_slots")
    )
    world_model = out / "world_model" / "checkpoints" / "last" / "pretrained_model"
    run_step("5. train the world model", world_model, train(
        "world_model", slots, "local/demo_slots", args.world_model_steps, f"--policy.init_from={savi}"
    ))  # fmt: skip
    policy = out / "action_decoder" / "checkpoints" / "last" / "pretrained_model"
    run_step("6. train the action decoder", policy, train(
        "action_decoder", slots, "local/demo_slots", args.action_decoder_steps,
        f"--policy.init_from={world_model}", *RECIPE_DECODER_FLAGS,
    ))  # fmt: skip
    eval_dir = out / "eval"
    run_step("7. lerobot-eval", eval_dir / "eval_info.json", eval_command(
        policy, eval_dir, args.eval_episodes, 2, "--env.task=block2block", "--env.blocks=4"
    ))  # fmt: skip
    overall = json.loads((eval_dir / "eval_info.json").read_text())["overall"]
    recipe_steps = "/".join(str(config_value(stage, "steps")) for stage in ("savi", "world_model", "action_decoder"))
    print(
        f"[demo] slotwm on block2block, 4 blocks: {overall['pc_success']:.1f}% success at 0.05 over "
        f"{overall['n_episodes']} episodes ({args.savi_steps}/{args.world_model_steps}/{args.action_decoder_steps} "
        f"training steps on {args.demos} demos; configs/cpu/'s are {recipe_steps})"
    )


if __name__ == "__main__":
    main()
