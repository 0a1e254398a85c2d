"""`make reproduce` / `slotwm-reproduce`: the paper's Table 1 in our simulator, through the commands a user types.

     1. `slotwm-data collect`: scripted-oracle block2block demos, 4 blocks, 64x64 (--demos, --action-noise)
     2. the picture of the empty scene when the SAVi's static slot draws it (configs/cpu/ does:
        static_slot_background): `slotwm-data background` estimates it from the demos for a SAVi that reads pixels
        only (configs/cpu/: first_slots_from_pixels), `slotwm-data empty-scene` renders it otherwise;
        lerobot-train SAVi (configs/cpu/savi.json), then fine-tune it on 8-frame clips
        (configs/cpu/savi_long_clips.json: slots trained on short clips lose their objects after them; with
        position tracking the fine-tune gains little, and --savi-long-clips-steps 0 skips it: `make recipe` does)
     3. `slotwm-quality savi`: FG-ARI and mBO of its slots on held-out episodes
     4. `slotwm-data extract-slots`
     5. lerobot-train the world model (configs/cpu/world_model.json), then `slotwm-quality world-model`, then
        `slotwm-data imagine`: its rollout from every frame, stored once for the action decoders
     6. lerobot-train the action decoder (configs/cpu/action_decoder.json, the recipe's decoder) four times, the
        rows differing only in the future steps it reads: 10 (ours, the paper's default), 0 + the instruction (ours
        without the world model), 1 and 5
     7. lerobot-train LeRobot's Diffusion Policy and ACT on the same demos, for the wall time steps 2, 5 and 6-ours
        took together (or --baseline-minutes), turned into steps by a short measured probe of each. They read the
        instruction's frozen embedding as observation.environment_state: the same demos are collected once more
        with `--instruction-state`, and they run with `--env.instruction_state=true`; `--rows act_blind
        diffusion_blind` trains them without it (a chance level: four blocks, no word of which to push), and
        `act_3x diffusion_3x` for 3x their steps (whether they still learn; ACT, whose learning rate is constant,
        goes on from its one-budget run where that has finished, so `--rows act` now and `--rows act_3x` later
        cost 3x the budget in all)
     8. `select_action` milliseconds of every policy (`slotwm-quality latency`)
     9. lerobot-eval of every row on every column (same --seed and --episodes for all)
    10. <out>/RESULTS.md and <out>/success_vs_threshold.png (`slotwm-reproduce-report`; rewritten after every
        evaluation, so the table fills in while the run goes on)

With --baseline-minutes (or --baseline-steps) and only baseline rows (`--rows act diffusion`), steps 2-6 are
skipped: the baselines need only the demos.

Everything goes under --out. A step whose result exists is skipped, an interrupted lerobot-train continues from its
last checkpoint, so rerunning the same command continues an interrupted experiment. `steps.jsonl` records every
command with its wall time. A quick run of the whole pipeline (minutes, numbers meaningless):

    slotwm-reproduce --out /tmp/r_smoke --demos 4 --savi-steps 2 --savi-long-clips-steps 2 \
        --world-model-steps 2 --action-decoder-steps 2 --baseline-minutes 0.2 --probe-steps 3 --episodes 2 \
        --episode-length 30 --quality-episodes 1
"""

import argparse
import datetime
import importlib.metadata
import importlib.util
import json
import math
import os
import shlex
import shutil
import statistics
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

from lerobot_slotwm.pipeline.commands import (
    BIN,
    CPU_CONFIGS,
    RECIPE_ACTION_NOISE,
    RECIPE_DECODER_FLAGS,
    background_command,
    collect_command,
    config_value,
    dataset_flags,
    draws_the_empty_scene,
    eval_command,
    extract_slots_command,
    imagine_command,
    object_locations_env_flags,
    run_step,
    train_command,
    uses_world_model,
)
from lerobot_slotwm.pipeline.report import (
    BASELINE_ROWS,
    COLUMNS,
    DEFAULT_ROWS,
    INSTRUCTED_BASELINE_ROWS,
    ROWS,
    Layout,
    baseline_policy,
    budget_multiple,
    ledger_entries,
    logged_step_seconds,
    one_budget_row,
    read_json,
    wall_seconds,
    write_report,
)

DEMOS_REPO_ID, SLOTS_REPO_ID = "local/reproduce_demos", "local/reproduce_slots"
IMAGINED_REPO_ID = "local/reproduce_imagined"
INSTRUCTION_DEMOS_REPO_ID = "local/reproduce_demos_instruction_state"

# The action decoder's rows: flags on top of configs/cpu/action_decoder.json (ActionDecoderConfig's fields). As in the
# paper's ablation they differ only in the future steps the decoder reads (all read the instruction token).
ACTION_DECODER_FLAGS = {
    "ours": ["--policy.action_decoder.num_future=10"],
    "no_world_model": RECIPE_DECODER_FLAGS,
    "future_1": ["--policy.action_decoder.num_future=1"],
    "future_5": ["--policy.action_decoder.num_future=5"],
}  # fmt: skip


# LeRobot's policies, from scratch (nothing can be downloaded) at 64x64; why each choice: report.setup_section.
BASELINE_FLAGS = {
    "diffusion": [
        "--policy.type=diffusion", "--policy.pretrained_backbone_weights=null", "--policy.use_group_norm=true",
        "--policy.crop_shape=[56,56]", "--policy.noise_scheduler_type=DDIM", "--policy.num_inference_steps=10",
        "--policy.horizon=16", "--policy.n_action_steps=8", "--policy.drop_n_last_frames=7",
    ],
    "act": [
        "--policy.type=act", "--policy.pretrained_backbone_weights=null", "--policy.chunk_size=20",
        "--policy.n_action_steps=10",
    ],
}  # fmt: skip
# An interrupted baseline run loses at most this fraction of its steps (a DP checkpoint is about 3 GB).
BASELINE_CHECKPOINTS = 3
# Our training runs whose wall times, added up, are the baselines' budget (the fine-tune where it runs).
OUR_TRAINING = ("savi", "savi_long_clips", "world_model", "imagine", "ours")


def write_plan(plan_path: Path, plan: dict) -> None:
    """A baseline's plan, outside its train_dir (which a retry clears): probed or given, it fixes the steps."""
    plan_path.parent.mkdir(parents=True, exist_ok=True)
    plan_path.write_text(json.dumps(plan, indent=2) + "\n")


def now() -> str:
    return datetime.datetime.now().isoformat(timespec="seconds")


def final_checkpoint(output: Path, steps: int) -> Path:
    """The checkpoint lerobot-train writes after its last step: the sign that a training run finished."""
    from lerobot.common.train_utils import get_step_identifier  # lerobot takes seconds to import: only when needed

    return output / "checkpoints" / get_step_identifier(steps, steps) / "pretrained_model"


def learning_rate_is_constant(policy: str) -> bool:
    """Whether LeRobot trains `policy` without a learning-rate schedule (ACT; Diffusion Policy decays it): then going on
    from a finished run of N steps to 3N trains as a run of 3N steps does."""
    from lerobot.policies.factory import make_policy_config

    return make_policy_config(policy).get_scheduler_preset() is None


class Experiment:
    """The steps of the module docstring, each a method; `run` executes (or, with --dry-run, prints) one command."""

    def __init__(self, args: argparse.Namespace):
        self.args, self.layout, self.dry_run = args, Layout(args.out), args.dry_run
        # The SAVi that every later step uses: the one fine-tuned on longer clips, or the first where that is skipped.
        self.fine_tunes = args.savi_long_clips_steps != 0
        self.final_savi = "savi_long_clips" if self.fine_tunes else "savi"

    # --- running and recording commands -------------------------------------------------------------------------------

    def run(self, step: str, title: str, done: Path, command: list[str], log: Path | None = None) -> None:
        """Run `command` unless `done` exists, and append the attempt (seconds, outcome) to steps.jsonl."""
        if done.exists():
            print(f"[reproduce] {title}: already done ({done})")
            return
        if self.dry_run:
            print(f"[reproduce] {title}: {shlex.join(command)}")
            return
        entry = {"step": step, "command": command, "resumed": "--resume=true" in command, "started": now()}
        start, entry["status"] = time.monotonic(), "failed"
        try:
            run_step(title, done, command, log, tag="reproduce")
            entry["status"] = "done"
        except KeyboardInterrupt:
            entry["status"] = "interrupted"
            raise
        finally:
            entry["seconds"] = time.monotonic() - start
            self.layout.ledger.parent.mkdir(parents=True, exist_ok=True)
            with self.layout.ledger.open("a") as ledger:
                ledger.write(json.dumps(entry) + "\n")

    def train(self, run: str, title: str, config: Path | None, steps: int, *flags: str, threads: int | None = None):
        """lerobot-train `run` to `steps`; `threads` (torch threads) None keeps this process's OMP_NUM_THREADS."""
        output = self.layout.train_dir(run)
        command = train_command(output, config, *flags, f"--steps={steps}", clear_unfinished=not self.dry_run)
        if threads is not None:
            command = ["env", f"OMP_NUM_THREADS={threads}", *command]
        self.run(run, title, final_checkpoint(output, steps), command, self.layout.log(run))

    def train_stage(
        self, run: str, title: str, stage: str, dataset: Path, repo_id: str, steps: int | None, *extra,
        threads: int | None = None,
    ):  # fmt: skip
        """One of our stages from its configs/cpu/ config; `steps` None keeps the config's, `threads` None this
        process's. Every stage gets the --savi-flag values: a later stage refuses an earlier one's SAVi unless it
        repeats its architecture."""
        steps = steps or config_value(stage, "steps")
        log_freq = min(config_value(stage, "log_freq"), steps)  # at least one log line: the speed table reads it
        # Many more steps than the config's would write a checkpoint every few hundred steps: at most ~10 per run.
        save_freq = max(config_value(stage, "save_freq"), math.ceil(steps / 10))
        self.train(
            run, title, CPU_CONFIGS / f"{stage}.json", steps, *dataset_flags(dataset, repo_id),
            f"--log_freq={log_freq}", f"--save_freq={save_freq}", *extra, *self.args.savi_flag,
            threads=threads,
        )  # fmt: skip

    # --- the steps ----------------------------------------------------------------------------------------------------

    def collect_demos(self) -> None:
        """The plain demos for our stages and the chance-level rows, the instruction's for the peers that read it:
        each only where a row asks for it (rows of peers reading the instruction alone skip the plain collection)."""
        if runs_our_stages(self.args) or any(row not in INSTRUCTED_BASELINE_ROWS for row in self.args.rows):
            demos = self.layout.demos
            command = collect_command(demos, DEMOS_REPO_ID, self.args.demos, self.args.action_noise)
            self.run("collect", "1. collect demos", demos, command)
        if any(row in INSTRUCTED_BASELINE_ROWS for row in self.args.rows):
            demos = self.layout.instruction_demos
            command = collect_command(
                demos, INSTRUCTION_DEMOS_REPO_ID, self.args.demos, self.args.action_noise, instruction_state=True
            )
            self.run("collect_instruction_state", "1. the same demos with the instruction's embedding", demos, command)

    def train_savi(self) -> None:
        background = []
        if draws_the_empty_scene(self.args.savi_flag):  # its SAVi draws the static slot from this picture
            picture, flags = self.layout.background, self.args.savi_flag
            command = background_command(picture, self.layout.demos, DEMOS_REPO_ID, flags)
            self.run("background", "2. the empty scene", picture, command)
            background = [f"--policy.background_image={picture}"]
        self.train_stage(
            "savi", "2. train SAVi", "savi", self.layout.demos, DEMOS_REPO_ID, self.args.savi_steps, *background,
            threads=self.args.savi_threads,
        )  # fmt: skip
        if not self.fine_tunes:
            print("[reproduce] 2. fine-tune SAVi on longer clips: skipped (--savi-long-clips-steps 0)")
            return
        self.train_stage(
            "savi_long_clips", "2. fine-tune SAVi on longer clips", "savi_long_clips", self.layout.demos,
            DEMOS_REPO_ID, self.args.savi_long_clips_steps, f"--policy.init_from={self.layout.checkpoint('savi')}",
            threads=self.args.savi_threads,
        )  # fmt: skip

    def savi_quality(self) -> None:
        out = self.layout.quality("savi")
        self.run("quality_savi", "3. SAVi quality", out, [
            str(BIN / "slotwm-quality"), "savi", f"--checkpoint={self.layout.checkpoint(self.final_savi)}",
            f"--out={out}", f"--episodes={self.args.quality_episodes}", "--device=cpu",
        ])  # fmt: skip

    def extract_slots(self) -> None:
        layout = self.layout
        command = extract_slots_command(
            layout.checkpoint(self.final_savi), layout.demos, DEMOS_REPO_ID, layout.slots, SLOTS_REPO_ID
        )
        self.run("extract_slots", "4. extract slots", layout.slots, command)

    def train_world_model(self) -> None:
        self.train_stage(
            "world_model", "5. train the world model", "world_model", self.layout.slots, SLOTS_REPO_ID,
            self.args.world_model_steps, f"--policy.init_from={self.layout.checkpoint(self.final_savi)}",
        )  # fmt: skip
        out = self.layout.quality("world_model")
        self.run("quality_world_model", "5. world-model imagination", out, [
            str(BIN / "slotwm-quality"), "world-model", f"--checkpoint={self.layout.checkpoint('world_model')}",
            f"--out={out}", f"--episodes={self.args.quality_episodes}", "--device=cpu",
        ])  # fmt: skip
        if any(uses_world_model(self.decoder_flags(row)) for row in self.decoder_rows()):
            layout = self.layout
            command = imagine_command(
                layout.checkpoint("world_model"), layout.slots, SLOTS_REPO_ID, layout.imagined, IMAGINED_REPO_ID
            )
            self.run("imagine", "5. store the world model's rollouts", layout.imagined, command)

    def decoder_rows(self) -> list[str]:
        """Ours first, also when its row is not asked for but a baseline's budget needs its wall time."""
        budget_needs_ours = budget_needs_our_training(self.args)
        return [row for row in ACTION_DECODER_FLAGS if row in self.args.rows or (row == "ours" and budget_needs_ours)]

    def decoder_flags(self, row: str) -> list[str]:
        """The row's flags, then --decoder-flag's (later flags win in lerobot-train)."""
        return [*ACTION_DECODER_FLAGS[row], *self.args.decoder_flag]

    def train_action_decoders(self) -> None:
        """Rows that read the world model's rollouts train on the imagined dataset, the others on the slots (so a
        run of only the no-world-model row skips `imagine`)."""
        layout = self.layout
        for row in self.decoder_rows():
            flags = self.decoder_flags(row)
            dataset, repo_id = (
                (layout.imagined, IMAGINED_REPO_ID) if uses_world_model(flags) else (layout.slots, SLOTS_REPO_ID)
            )
            self.train_stage(
                row, f"6. train the action decoder, {ROWS[row]}", "action_decoder", dataset, repo_id,
                self.args.action_decoder_steps, f"--policy.init_from={layout.checkpoint('world_model')}", *flags,
            )  # fmt: skip

    def train_baselines(self) -> None:
        for row in BASELINE_ROWS:
            if row not in self.args.rows:
                continue
            steps = self.baseline_steps(row)
            if steps is None:  # dry run: the probe has not run
                print(f"[reproduce] 7. train {ROWS[row]}: {BASELINE_CHECKPOINTS} checkpoints, steps from the probe")
                continue
            if budget_multiple(row) > 1:
                self.continue_one_budget_run(row)
            # A longer run saves at every multiple of its one-budget row's steps: the first is that row's model.
            save_freq = steps // budget_multiple(row) if budget_multiple(row) > 1 else steps / BASELINE_CHECKPOINTS
            self.train(
                row, f"7. train {ROWS[row]}", None, steps, *self.baseline_flags(row, steps),
                f"--save_freq={math.ceil(save_freq)}", f"--log_freq={min(50, steps)}",
            )  # fmt: skip

    def continue_one_budget_run(self, row: str) -> None:
        """A longer run of a policy whose learning rate is constant (ACT) goes on from its one-budget row's finished
        run instead of training those steps again: lerobot-train resumes from a copy of that run's last checkpoint.
        Diffusion Policy's learning rate decays to the end of its run, so its longer run starts afresh."""
        base = one_budget_row(row)
        source = final_checkpoint(self.layout.train_dir(base), self.baseline_steps(base)).parent
        output = self.layout.train_dir(row)
        if output.exists() or not source.exists() or not learning_rate_is_constant(baseline_policy(row)):
            return
        if self.dry_run:
            print(f"[reproduce] 7. {ROWS[row]}: continues from {source}")
            return
        plan = read_json(self.layout.baseline_plan(row))
        write_plan(self.layout.baseline_plan(row), {**plan, "continued_from": str(source)})
        partial = output.with_name(f"{output.name}.partial")  # renamed once whole: an interrupted copy is redone
        shutil.rmtree(partial, ignore_errors=True)
        shutil.copytree(source, partial / "checkpoints" / source.name)
        (partial / "checkpoints" / "last").symlink_to(source.name)  # where lerobot-train resumes (train_command)
        partial.rename(output)

    def baseline_flags(self, row: str, steps: int) -> list[str]:
        if row in INSTRUCTED_BASELINE_ROWS:
            dataset = dataset_flags(self.layout.instruction_demos, INSTRUCTION_DEMOS_REPO_ID)
        else:
            dataset = dataset_flags(self.layout.demos, DEMOS_REPO_ID)
        flags = [
            *BASELINE_FLAGS[baseline_policy(row)], "--policy.device=cpu", "--policy.push_to_hub=false", *dataset,
            f"--batch_size={self.args.baseline_batch_size}", "--num_workers=1", f"--job_name={row}",
        ]  # fmt: skip
        # LeRobot's 500 warm-up steps could be longer than the whole run; ours warm up 5%
        if baseline_policy(row) == "diffusion":
            flags.append(f"--policy.scheduler_warmup_steps={max(1, round(0.05 * steps))}")
        return flags

    def baseline_steps(self, row: str) -> int | None:
        """Steps that fill the budget at the speed a short probe run measured; fixed once written (a rerun keeps it)."""
        plan_path = self.layout.baseline_plan(row)
        if budget_multiple(row) > 1:
            return self.longer_baseline_steps(row, plan_path)
        given = self.args.baseline_steps.get(row)
        if given is not None:
            return self.given_baseline_steps(row, plan_path, given)
        if not plan_path.exists():
            budget_s, budget_from = self.baseline_budget()
            probe, steps = f"probe_{row}", self.args.probe_steps
            log = self.layout.log(probe)
            if not self.dry_run:
                log.unlink(missing_ok=True)  # a failed earlier probe's lines would mix into the median
            command = train_command(
                self.layout.train_dir(probe), None, *self.baseline_flags(row, steps), f"--steps={steps}",
                "--log_freq=1", "--save_checkpoint=false", clear_unfinished=not self.dry_run,
            )  # fmt: skip
            self.run(probe, f"7. probe {ROWS[row]} ({steps} steps)", plan_path, command, log)
            if self.dry_run:
                return None
            self.write_baseline_plan(row, plan_path, budget_s, budget_from, log)
        return read_json(plan_path)["steps"]

    def longer_baseline_steps(self, row: str, plan_path: Path) -> int | None:
        """A multiple of its one-budget row's steps (probed or given), planned with them."""
        base = one_budget_row(row)
        base_steps = self.baseline_steps(base)
        if base_steps is None:
            return None
        steps = base_steps * budget_multiple(row)
        if not plan_path.exists() and not self.dry_run:
            write_plan(plan_path, {"steps": steps, "multiple_of": base, "flags": self.baseline_flags(row, steps)})
        return steps

    def given_baseline_steps(self, row: str, plan_path: Path, steps: int) -> int:
        """--baseline-steps: an earlier run's plan repeated (on another machine, where its checkpoints are not), no
        probe; an existing plan for other steps is refused, since its checkpoints would continue the wrong run."""
        plan = read_json(plan_path)
        if plan is not None and plan["steps"] != steps:
            raise RuntimeError(
                f"{plan_path} plans {plan['steps']} steps for {row}, --baseline-steps gives {steps}: "
                "drop the flag to continue that run, or give another --out"
            )
        if plan is None and not self.dry_run:
            write_plan(
                plan_path, {"steps": steps, "budget_from": "--baseline-steps", "flags": self.baseline_flags(row, steps)}
            )
        return steps

    def baseline_budget(self) -> tuple[float, str]:
        if self.args.baseline_minutes is not None:
            return 60 * self.args.baseline_minutes, "--baseline-minutes"
        entries = ledger_entries(self.layout)
        runs = [run for run in OUR_TRAINING if run != "savi_long_clips" or self.fine_tunes]
        walls = {run: wall_seconds(entries, run) for run in runs}
        if any(wall is None for wall in walls.values()):
            if self.dry_run:
                return math.nan, "our training's wall time"
            raise RuntimeError(
                f"no finished wall time of {[run for run, wall in walls.items() if wall is None]} in "
                f"{self.layout.ledger} (trained by an earlier version or by hand?): pass --baseline-minutes"
            )
        return sum(walls.values()), " + ".join(f"{run} {wall:.0f} s" for run, wall in walls.items())

    def write_baseline_plan(self, row: str, plan_path: Path, budget_s: float, budget_from: str, log: Path) -> None:
        probe = f"probe_{row}"
        step_seconds = logged_step_seconds(log)
        if len(step_seconds) < 2:
            raise RuntimeError(f"{log}: the probe logged {len(step_seconds)} steps, need 2 (--probe-steps >= 2)")
        per_step = statistics.median(step_seconds[1:])  # the first step warms up
        startup = max(0.0, wall_seconds(ledger_entries(self.layout), probe) - sum(step_seconds))
        steps = max(1, math.floor((budget_s - startup) / per_step))
        plan = {
            "steps": steps, "budget_s": budget_s, "budget_from": budget_from, "probe_steps": self.args.probe_steps,
            "probe_logged_steps": len(step_seconds) - 1, "probe_step_s": per_step, "probe_startup_s": startup,
            "flags": self.baseline_flags(row, steps),
        }  # fmt: skip
        write_plan(plan_path, plan)
        print(f"[reproduce] 7. {ROWS[row]}: {steps} steps ({budget_s:.0f} s budget, {per_step:.3f} s/step)")

    def measure_latency(self) -> None:
        for row in self.args.rows:
            out = self.layout.latency(row)
            self.run(f"latency_{row}", f"8. select_action latency, {ROWS[row]}", out, [
                str(BIN / "slotwm-quality"), "latency",
                f"--policy={self.layout.checkpoint(row)}", "--rounds=1", f"--calls-per-round={self.args.latency_calls}",
                f"--out={out}",
            ])  # fmt: skip

    def evaluate(self) -> None:
        """Column by column, so that the first column of the table is complete early."""
        args = self.args
        for column in args.columns:
            for row in args.rows:
                out = self.layout.eval_dir(row, column)
                if row in INSTRUCTED_BASELINE_ROWS:
                    inputs = ["--env.instruction_state=true"]
                else:
                    inputs = [] if row in BASELINE_ROWS else object_locations_env_flags(args.savi_flag)
                command = eval_command(
                    self.layout.checkpoint(row), out, args.episodes, args.eval_batch_size,
                    *COLUMNS[column].env_flags(), f"--env.episode_length={args.episode_length}", f"--seed={args.seed}",
                    *inputs, async_envs=args.async_envs,
                )  # fmt: skip
                self.run(f"eval_{row}_{column}", f"9. eval {row} on {column}", out / "eval_info.json", command)
                if not self.dry_run:
                    write_report(self.layout)

    def write_settings(self) -> None:
        settings = {key: value for key, value in vars(self.args).items() if key not in ("out", "dry_run")}
        self.layout.out.mkdir(parents=True, exist_ok=True)
        (self.layout.out / "settings.json").write_text(json.dumps(settings, indent=2) + "\n")


# --- the machine ------------------------------------------------------------------------------------------------------


# glibc's settings that `make recipe` passes (Makefile, KEEP_FREED_MEMORY): they change every stage's speed.
MALLOC_SETTINGS = ("MALLOC_MMAP_MAX_", "MALLOC_TRIM_THRESHOLD_")
# Recorded per run: the same settings gave other digits under another install, so a run says which.
RECORDED_PACKAGES = ("torch", "numpy", "pybullet", "lerobot", "transformers")


def cpu_model() -> str:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return "unknown CPU model"


@contextmanager
def recorded_run(layout: Layout):
    """Append this invocation (start, end, load averages, package versions, OpenMP settings) to machine.json.

    Invocations side by side on one --out each rewrite only their own entry (matched by start time and process)."""
    run = {"start": now(), "pid": os.getpid(), "loadavg_start": os.getloadavg(), "argv": sys.argv}
    run["packages"] = {name: importlib.metadata.version(name) for name in RECORDED_PACKAGES}

    def save():
        machine = read_json(layout.machine) or {"runs": []}
        machine.update(nproc=len(os.sched_getaffinity(0)), cpu_model=cpu_model())
        machine.update(omp_num_threads=os.environ.get("OMP_NUM_THREADS", "unset"))
        machine.update(omp_wait_policy=os.environ.get("OMP_WAIT_POLICY", "unset"))
        machine.update({name: os.environ.get(name, "unset") for name in MALLOC_SETTINGS})
        mine = [
            i
            for i, entry in enumerate(machine["runs"])
            if (entry["start"], entry.get("pid")) == (run["start"], run["pid"])
        ]
        if mine:
            machine["runs"][mine[0]] = run
        else:
            machine["runs"].append(run)
        layout.machine.write_text(json.dumps(machine, indent=2) + "\n")

    save()
    run["status"] = "failed"
    try:
        yield
        run["status"] = "finished"
    except KeyboardInterrupt:
        run["status"] = "interrupted"
        raise
    finally:
        run.update(end=now(), loadavg_end=os.getloadavg())
        save()


# --- the command line -------------------------------------------------------------------------------------------------


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("outputs/reproduce"), help="folder for everything")
    parser.add_argument("--demos", type=int, default=2000, help="oracle block2block demos to train on")
    parser.add_argument(
        "--action-noise", type=float, default=RECIPE_ACTION_NOISE,
        help="collect the demos with this much noise on the executed actions (metres; `slotwm-data collect`): "
        "the recorded actions show how to come back to the path",
    )  # fmt: skip
    parser.add_argument("--savi-steps", type=int, default=None, help="default: configs/cpu/savi.json's steps")
    parser.add_argument(
        "--savi-long-clips-steps",
        type=int,
        default=None,
        help="default: configs/cpu/savi_long_clips.json's steps; 0 skips it (later steps use the first SAVi)",
    )
    parser.add_argument(
        "--savi-threads", type=int, default=None,
        help="torch threads (OMP_NUM_THREADS) of SAVi's training and fine-tune only (default: this process's): "
        "2 ran its lerobot-train steps 1.13x faster than 1 on 2 cores; the small decoder ran slower with 2, so the "
        "other stages keep this process's",
    )  # fmt: skip
    parser.add_argument("--world-model-steps", type=int, default=None, help="default: the config's steps")
    parser.add_argument("--action-decoder-steps", type=int, default=None, help="default: the config's (each row)")
    parser.add_argument(
        "--baseline-minutes", type=float, default=None,
        help="training time of DP and ACT each (default: the measured wall time of SAVi + world model + ours)",
    )  # fmt: skip
    parser.add_argument(
        "--baseline-steps", action="append", default=[], metavar="ROW=STEPS",
        help="train that baseline for STEPS steps instead of probing, e.g. diffusion=1521: repeats an earlier run's "
        "plan (its report gives the steps) where its checkpoints are not, such as a new machine (repeatable)",
    )  # fmt: skip
    parser.add_argument("--baseline-batch-size", type=int, default=8, help="DP and ACT batch size (LeRobot's default)")
    parser.add_argument("--probe-steps", type=int, default=10, help="steps of the probe that times DP and ACT")
    parser.add_argument("--episodes", type=int, default=200, help="evaluation episodes per cell (the paper's 200)")
    parser.add_argument("--eval-batch-size", type=int, default=10, help="envs stepped together in lerobot-eval")
    parser.add_argument(
        "--async-envs", action=argparse.BooleanOptionalAction, default=True,
        help="lerobot-eval steps its envs in worker processes (--eval.use_async_envs): the same episodes, 1.45x "
        "faster stepping on 2 cores once the workers have started",
    )  # fmt: skip
    parser.add_argument(
        "--seed", type=int, default=1_000_000,
        help="first evaluation episode's seed, the same for every cell (far above collect's seeds, which start at 0)",
    )  # fmt: skip
    parser.add_argument("--episode-length", type=int, default=200, help="evaluation step cap (the paper's 200)")
    parser.add_argument("--quality-episodes", type=int, default=10, help="held-out episodes for slotwm-quality")
    parser.add_argument("--latency-calls", type=int, default=20, help="timed select_action calls per policy")
    parser.add_argument(
        "--rows", nargs="+", choices=list(ROWS), default=list(DEFAULT_ROWS),
        help=f"rows to train and evaluate (default: all but the chance-level rows "
        f"{', '.join(row for row in ROWS if row not in DEFAULT_ROWS)})",
    )  # fmt: skip
    parser.add_argument("--columns", nargs="+", choices=list(COLUMNS), default=list(COLUMNS), help="columns to run")
    parser.add_argument(
        "--savi-flag", action="append", default=[], metavar="--policy.savi.FIELD=VALUE",
        help="a SAVi variant for every one of our training stages, e.g. "
        "--savi-flag=--policy.savi.position_tracking=true (repeatable; give it with '=', its value starts with --)",
    )  # fmt: skip
    parser.add_argument(
        "--decoder-flag", action="append", default=[], metavar="--policy.FIELD=VALUE",
        help="a flag for every action-decoder row, after the row's own, e.g. --decoder-flag=--policy.optimizer_lr=5e-4 "
        "(repeatable; give it with '=')",
    )  # fmt: skip
    parser.add_argument("--dry-run", action="store_true", help="print the commands that would run, run nothing")
    args = parser.parse_args(argv)
    for flag in args.savi_flag:
        if not flag.startswith("--policy.savi.") or "=" not in flag:
            parser.error(f"--savi-flag takes a --policy.savi.FIELD=VALUE flag of SAViConfig, got {flag!r}")
    for flag in args.decoder_flag:
        if not flag.startswith("--policy.") or "=" not in flag:
            parser.error(f"--decoder-flag takes a --policy.FIELD=VALUE flag, got {flag!r}")
    for flag in ("demos", "savi_steps", "savi_long_clips_steps", "savi_threads", "world_model_steps",
                 "action_decoder_steps", "baseline_batch_size", "episodes", "eval_batch_size", "episode_length",
                 "quality_episodes", "latency_calls"):  # fmt: skip
        value, least = getattr(args, flag), 0 if flag == "savi_long_clips_steps" else 1  # 0 skips the fine-tune
        if value is not None and value < least:
            parser.error(f"--{flag.replace('_', '-')} must be at least {least}, got {value}")
    if args.probe_steps < 2:
        parser.error(f"--probe-steps must be at least 2 (its first step is left out), got {args.probe_steps}")
    if not args.action_noise >= 0:
        parser.error(f"--action-noise must be >= 0, got {args.action_noise}")
    args.baseline_steps = parse_baseline_steps(parser, args.baseline_steps)
    if args.baseline_minutes is not None and args.baseline_minutes <= 0:
        parser.error(f"--baseline-minutes must be positive, got {args.baseline_minutes}")
    diffusion_rows = [row for row in args.rows if baseline_policy(row) == "diffusion"]
    if diffusion_rows and not args.dry_run and importlib.util.find_spec("diffusers") is None:  # a plan needs none
        parser.error(
            f"--rows {' '.join(diffusion_rows)} need the diffusers package, which LeRobot's Diffusion Policy imports: "
            "pip install -e '.[bench]' (make reproduce installs it)"
        )
    return args


def parse_baseline_steps(parser: argparse.ArgumentParser, values: list[str]) -> dict[str, int]:
    steps = {}
    rows = [row for row in BASELINE_ROWS if budget_multiple(row) == 1]  # a longer row's steps follow from these
    for value in values:
        row, _, count = value.partition("=")
        if row not in rows or not count.isdigit() or int(count) < 1:
            parser.error(f"--baseline-steps takes ROW=STEPS with ROW in {rows} and STEPS >= 1, got {value!r}")
        steps[row] = int(count)
    return steps


def budget_needs_our_training(args: argparse.Namespace) -> bool:
    """Whether a baseline row's steps come from a budget of our training's wall time: none given by minutes or
    steps."""
    probed = [row for row in args.rows if row in BASELINE_ROWS and row not in args.baseline_steps]
    return args.baseline_minutes is None and bool(probed)


def runs_our_stages(args: argparse.Namespace) -> bool:
    """Whether SAVi, the world model and a decoder train: for a row of ours, or to time the baselines' budget. The
    baselines need only the demos: with their budget or steps given and no row of ours, our stages are skipped."""
    return budget_needs_our_training(args) or not set(args.rows) <= set(BASELINE_ROWS)


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    experiment = Experiment(args)
    ours = (
        experiment.train_savi, experiment.savi_quality, experiment.extract_slots, experiment.train_world_model,
        experiment.train_action_decoders,
    ) if runs_our_stages(args) else ()  # fmt: skip
    steps = (
        experiment.collect_demos, *ours, experiment.train_baselines, experiment.measure_latency, experiment.evaluate,
    )  # fmt: skip
    if args.dry_run:
        for step in steps:
            step()
        return
    experiment.write_settings()
    with recorded_run(experiment.layout):
        for step in steps:
            step()
    print(f"[reproduce] wrote {write_report(experiment.layout)}")


def cli(argv: list[str] | None = None) -> None:
    """`slotwm-reproduce`: main with a one-line error for a failed command or an inconsistent experiment folder."""
    try:
        main(argv)
    except subprocess.CalledProcessError as error:
        sys.exit(f"[reproduce] failed: {shlex.join(error.cmd)} exited with {error.returncode}; rerun to continue")
    except RuntimeError as error:
        sys.exit(f"[reproduce] error: {error}")


if __name__ == "__main__":
    cli()
