"""The pipeline's commands (slotwm-data, lerobot-train, lerobot-eval), built once for the demo and the experiment.

Every command is the one a user would type; `run_step` runs it unless its result already exists, so an interrupted
pipeline continues where it stopped.
"""

import json
import shlex
import shutil
import subprocess
import sys
import time
from importlib.resources import files
from pathlib import Path

BIN = Path(sys.executable).parent
# The shipped configs travel with the package (the repository's top-level configs/ is a link to this folder).
CONFIGS = Path(str(files("lerobot_slotwm") / "configs"))
CPU_CONFIGS = CONFIGS / "cpu"
IMAGE_SIZE = 64
NUM_FUTURE_FLAG = "--policy.action_decoder.num_future="
# The decoder that `make recipe` and `make demo` train: configs/cpu/action_decoder.json's (it reads the instruction)
# with no future step, since on a CPU the world model's rollouts have not yet paid (README, Results).
RECIPE_DECODER_FLAGS = [f"{NUM_FUTURE_FLAG}0"]
# The demos' noise on the executed actions (metres): the recorded actions then show how to come back to the path.
RECIPE_ACTION_NOISE = 0.01
# The SAVi that `make recipe` trains (configs/cpu/savi.json, its 2,000 demos), shipped as a LeRobot checkpoint folder
# so that `make demo` spends its minutes on the stages that learn to act, as LeRobot's ACT starts from a pretrained
# ResNet.
PACKAGED_SAVI = Path(str(files("lerobot_slotwm") / "pretrained" / "savi_cpu"))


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


def collect_command(
    root: Path, repo_id: str, episodes: int, action_noise: float = 0.0, instruction_state: bool = False
) -> list[str]:
    """Scripted-oracle block2block demos with the 4 seen blocks at IMAGE_SIZE, the data every stage trains on
    (`action_noise` > 0: executed with that much noise, the oracle's actions recorded; `instruction_state`: with each
    frame's instruction embedding as observation.environment_state, for LeRobot's policies)."""
    noise = [f"--action-noise={action_noise}"] if action_noise else []
    noise += ["--instruction-state"] if instruction_state else []
    return [
        str(BIN / "slotwm-data"), "collect", "--task=block2block", "--blocks=4", f"--episodes={episodes}",
        "--image-size", str(IMAGE_SIZE), str(IMAGE_SIZE), "--storage=image", "--workers=2", *noise,
        f"--repo-id={repo_id}", f"--root={root}", "--resume",
    ]  # fmt: skip


def config_value(stage: str, key: str):
    """A top-level field of configs/cpu/<stage>.json."""
    return json.loads((CPU_CONFIGS / f"{stage}.json").read_text())[key]


def savi_setting(savi_flags: list[str], field: str):
    """configs/cpu/savi.json's `policy.savi.<field>` with these --policy.savi flags on top (the last one wins, as
    for lerobot-train); a flag's value is returned as written."""
    prefix = f"--policy.savi.{field}="
    for flag in reversed(savi_flags):
        if flag.startswith(prefix):
            return flag[len(prefix) :]
    return config_value("savi", "policy")["savi"].get(field)


def _is_true(value) -> bool:
    return value is True or str(value).lower() in ("true", "1", "yes")


def draws_the_empty_scene(savi_flags: list[str]) -> bool:
    """Whether the SAVi has its static slot draw the empty scene (`savi.static_slot_background`): its training then
    needs the picture."""
    return _is_true(savi_setting(savi_flags, "static_slot_background"))


def reads_pixels_only(savi_flags: list[str]) -> bool:
    """Whether the SAVi starts from nothing but the frames: unconditioned, or finding the objects in the first frame
    (`savi.first_slots_from_pixels`). Otherwise it reads the simulator's object locations, at evaluation too."""
    conditioned = int(savi_setting(savi_flags, "num_conditioned_slots") or 0) > 0
    return not conditioned or _is_true(savi_setting(savi_flags, "first_slots_from_pixels"))


def background_command(out: Path, demos: Path, demos_repo_id: str, savi_flags: list[str]) -> list[str]:
    """The picture of the SAVi's static slot: estimated from the demos' own frames for a SAVi that reads pixels only
    (as for Google's recordings), else our simulator's render of the empty scene."""
    if reads_pixels_only(savi_flags):
        return [
            str(BIN / "slotwm-data"), "background", f"--dataset-repo-id={demos_repo_id}", f"--dataset-root={demos}",
            f"--out={out}",
        ]  # fmt: skip
    return [str(BIN / "slotwm-data"), "empty-scene", f"--out={out}", "--image-size", str(IMAGE_SIZE), str(IMAGE_SIZE)]


def object_locations_env_flags(savi_flags: list[str]) -> list[str]:
    """lerobot-eval's env flags for our policy: the simulator's object locations only for a SAVi that starts from
    them."""
    return [] if reads_pixels_only(savi_flags) else ["--env.object_locations=true"]


def uses_world_model(decoder_flags: list[str]) -> bool:
    """Whether an action decoder trained with these flags reads the world model's rollout: its number of future
    steps is not 0 (as for lerobot-train, the last flag wins; none keeps the config's, which reads the rollout)."""
    values = [flag.removeprefix(NUM_FUTURE_FLAG) for flag in decoder_flags if flag.startswith(NUM_FUTURE_FLAG)]
    return not values or int(values[-1]) != 0


def extract_slots_command(savi: Path, demos: Path, demos_repo_id: str, slots: Path, slots_repo_id: str) -> list[str]:
    return [
        str(BIN / "slotwm-data"), "extract-slots", f"--savi={savi}", f"--dataset-repo-id={demos_repo_id}",
        f"--dataset-root={demos}", f"--repo-id={slots_repo_id}", f"--root={slots}", "--resume",
    ]  # fmt: skip


def imagine_command(world_model: Path, slots: Path, slots_repo_id: str, imagined: Path, imagined_repo_id: str):
    """The world model's rollout from every frame, stored once so the action decoder need not roll out each step."""
    return [
        str(BIN / "slotwm-data"), "imagine", f"--world-model={world_model}", f"--dataset-repo-id={slots_repo_id}",
        f"--dataset-root={slots}", f"--repo-id={imagined_repo_id}", f"--root={imagined}", "--resume",
    ]  # fmt: skip


def eval_command(
    policy: Path, output: Path, episodes: int, batch_size: int, *env_flags: str, async_envs: bool = False
) -> list[str]:
    """lerobot-eval in our simulator at IMAGE_SIZE. Synchronous envs by default: starting a worker process per env
    takes seconds each on 2 cores, which only many episodes pay back."""
    return [
        str(BIN / "lerobot-eval"), f"--policy.path={policy}", "--env.type=language_table",
        f"--env.observation_height={IMAGE_SIZE}", f"--env.observation_width={IMAGE_SIZE}", *env_flags,
        f"--eval.n_episodes={episodes}", f"--eval.batch_size={batch_size}",
        f"--eval.use_async_envs={str(async_envs).lower()}", f"--output_dir={output}",
    ]  # fmt: skip
