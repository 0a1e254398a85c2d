"""The paper's Table 1 as reproduced by `slotwm-reproduce`: what the table is, where each run's files
lie under --out, and the report written from them (RESULTS.md, success_vs_threshold.png).

The report reads only files: rerun it on a finished or half-finished experiment with

    slotwm-reproduce-report --out outputs/reproduce

A cell whose evaluation has not run (or not finished) shows "not run"; nothing is filled in from elsewhere.
"""

import argparse
import itertools
import json
import re
import shlex
import shutil
import statistics
from dataclasses import dataclass
from pathlib import Path

from PIL import Image, ImageDraw, ImageFont

# --- the table --------------------------------------------------------------------------------------------------------

ROWS = {
    "ours": "ours (10 future steps)",
    "no_world_model": "ours w/o world model (0 future steps + instruction)",
    "future_1": "1 future step",
    "future_5": "5 future steps",
    "diffusion": "Diffusion Policy (LeRobot), reads the instruction",
    "act": "ACT (LeRobot), reads the instruction",
    "diffusion_3x": "Diffusion Policy (LeRobot), reads the instruction, 3x the training time",
    "act_3x": "ACT (LeRobot), reads the instruction, 3x the training time",
    "diffusion_blind": "Diffusion Policy (LeRobot), reads no instruction: chance level",
    "act_blind": "ACT (LeRobot), reads no instruction: chance level",
}
SLOTWM_ROWS = ("ours", "no_world_model", "future_1", "future_5")
# LeRobot's policies, unchanged. Those that read the instruction get its frozen embedding as
# observation.environment_state (`slotwm-data collect --instruction-state`, `--env.instruction_state=true`); the
# blind ones see only the frames and the robot state, so with four blocks on the board they can only guess the goal.
# The rows named with LONGER_SUFFIX train for LONGER_BUDGET times their row's steps: whether the peers still learn.
BASELINE_ROWS = ("diffusion", "act", "diffusion_3x", "act_3x", "diffusion_blind", "act_blind")
INSTRUCTED_BASELINE_ROWS = ("diffusion", "act", "diffusion_3x", "act_3x")
EQUAL_BUDGET_PEERS = ("diffusion", "act")  # trained for the wall time of our training: what ours is compared with
LONGER_BUDGET = 3
LONGER_SUFFIX = f"_{LONGER_BUDGET}x"
DEFAULT_ROWS = tuple(row for row in ROWS if row in SLOTWM_ROWS or row in INSTRUCTED_BASELINE_ROWS)


def baseline_policy(row: str) -> str:
    """The LeRobot policy type of a baseline row."""
    return one_budget_row(row.removesuffix("_blind"))


def budget_multiple(row: str) -> int:
    """How many times its one-budget row's steps a baseline row trains for."""
    return LONGER_BUDGET if row.endswith(LONGER_SUFFIX) else 1


def one_budget_row(row: str) -> str:
    """The row whose steps a longer-budget row multiplies ("act_3x" -> "act")."""
    return row.removesuffix(LONGER_SUFFIX)


@dataclass(frozen=True)
class Column:
    label: str
    task: str
    blocks: str
    success_threshold: float

    def env_flags(self) -> list[str]:
        return [
            f"--env.task={self.task}",
            f"--env.blocks={self.blocks}",
            f"--env.success_threshold={self.success_threshold}",
        ]


# Unseen tasks and blocks use the 0.05 threshold, as in the paper (block2absolute and block2blockrelative keep the
# original simulator's own success rules; the flag is passed anyway so every column's command has the same form).
COLUMNS = {
    "seen_0.05": Column("seen 0.05", "block2block", "4", 0.05),
    "seen_0.075": Column("seen 0.075", "block2block", "4", 0.075),
    "seen_0.1": Column("seen 0.1", "block2block", "4", 0.1),
    "t1_pole": Column("T1 pole", "block2pole", "4", 0.05),
    "t2_absolute": Column("T2 absolute", "block2absolute", "4", 0.05),
    "t3_block_relative": Column("T3 block-relative", "block2blockrelative", "4", 0.05),
    "unseen_blocks": Column("unseen blocks", "block2block", "4-unseen", 0.05),
}
THRESHOLD_COLUMNS = ("seen_0.05", "seen_0.075", "seen_0.1")

# Success rates in % of the paper: Table 1, row "ours", and Table 4 (the future steps given to the decoder).
PAPER = {
    "ours": dict(zip(COLUMNS, (50.0, 61.5, 73.0, 24.5, 16.0, 26.5, 38.0), strict=True)),
    "no_world_model": {"seen_0.05": 2.5},
    "future_1": {"seen_0.05": 33.5},
    "future_5": {"seen_0.05": 47.0},
}

# --- where the files lie ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Layout:
    """Every path the experiment writes, in one place, for the runner and the report alike."""

    out: Path

    @property
    def demos(self) -> Path:
        return self.out / "data" / "demos"

    @property
    def instruction_demos(self) -> Path:
        """The same demos (same seeds) with each frame's instruction embedding, for the baselines that read it."""
        return self.out / "data" / "demos_instruction_state"

    @property
    def background(self) -> Path:
        return self.out / "data" / "background.png"

    @property
    def slots(self) -> Path:
        return self.out / "data" / "slots"

    @property
    def imagined(self) -> Path:
        """The slots dataset with the world model's rollouts (`slotwm-data imagine`), which the decoders train on."""
        return self.out / "data" / "imagined"

    def train_dir(self, run: str) -> Path:
        return self.out / "train" / run

    def checkpoint(self, run: str) -> Path:
        return self.train_dir(run) / "checkpoints" / "last" / "pretrained_model"

    def log(self, step: str) -> Path:
        return self.out / "logs" / f"{step}.log"

    def quality(self, model: str) -> Path:
        return self.out / "quality" / model

    def eval_dir(self, row: str, column: str) -> Path:
        return self.out / "eval" / row / column

    def baseline_plan(self, row: str) -> Path:
        """The steps a baseline trains for, worked out from its probe (outside train_dir, which a retry clears)."""
        return self.out / "baselines" / f"{row}_steps.json"

    def latency(self, row: str) -> Path:
        return self.out / "latency" / f"{row}.json"

    @property
    def ledger(self) -> Path:
        """One JSON line per command attempt: step, command, seconds, status, resumed."""
        return self.out / "steps.jsonl"

    @property
    def machine(self) -> Path:
        return self.out / "machine.json"

    @property
    def results(self) -> Path:
        return self.out / "RESULTS.md"

    @property
    def plot(self) -> Path:
        return self.out / "success_vs_threshold.png"

    @property
    def imagination_still(self) -> Path:
        return self.out / "imagination.png"


def read_json(path: Path) -> dict | None:
    return json.loads(path.read_text()) if path.exists() else None


def ledger_entries(layout: Layout) -> list[dict]:
    if not layout.ledger.exists():
        return []
    return [json.loads(line) for line in layout.ledger.read_text().splitlines() if line.strip()]


def wall_seconds(entries: list[dict], step: str) -> float | None:
    """Wall time a step took to finish: its last fresh attempt plus the resumed attempts after it.

    A fresh attempt starts over (what came before it was thrown away); a resumed one continues from a checkpoint, so
    its time adds up. None while the step has not finished.
    """
    total, finished = None, False
    for entry in entries:
        if entry["step"] != step:
            continue
        total = entry["seconds"] if not entry["resumed"] or total is None else total + entry["seconds"]
        finished = entry["status"] == "done"
    return total if finished else None


TRAIN_LOG_LINE = re.compile(r"updt_s:([0-9.]+) data_s:([0-9.]+)")


def logged_step_seconds(log: Path) -> list[float]:
    """lerobot-train's logged seconds per training step (update + data loading), one value per log line.

    Each log line holds the averages over the `log_freq` steps since the previous line.
    """
    if not log.exists():
        return []
    return [float(update) + float(data) for update, data in TRAIN_LOG_LINE.findall(log.read_text(errors="replace"))]


# --- the report -------------------------------------------------------------------------------------------------------


def cell_result(layout: Layout, row: str, column: str) -> dict | None:
    info = read_json(layout.eval_dir(row, column) / "eval_info.json")
    return None if info is None else info["overall"]


def percent(value: float | None) -> str:
    return "—" if value is None else f"{value:.1f}%"


def success_table(layout: Layout) -> list[str]:
    lines = ["| policy | " + " | ".join(column.label for column in COLUMNS.values()) + " |"]
    lines.append("|---|" + "---|" * len(COLUMNS))
    for row, label in ROWS.items():
        cells = []
        for column in COLUMNS:
            result = cell_result(layout, row, column)
            cells.append("not run" if result is None else f"{result['pc_success']:.1f}% (n={result['n_episodes']})")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return lines


def paper_table() -> list[str]:
    lines = ["| policy (paper) | " + " | ".join(column.label for column in COLUMNS.values()) + " |"]
    lines.append("|---|" + "---|" * len(COLUMNS))
    for row, numbers in PAPER.items():
        lines.append(f"| {ROWS[row]} | " + " | ".join(percent(numbers.get(column)) for column in COLUMNS) + " |")
    return lines


def ratio_table(layout: Layout) -> list[str]:
    """Each of our rows that ran / the better of the instruction-reading Diffusion Policy and ACT trained for the same
    time, per column."""
    lines = [
        "| | " + " | ".join(column.label for column in COLUMNS.values()) + " |",
        "|---|" + "---|" * len(COLUMNS),
    ]
    peers_by_column = {
        column: {
            peer: result for peer in EQUAL_BUDGET_PEERS if (result := cell_result(layout, peer, column)) is not None
        }
        for column in COLUMNS
    }
    for row in SLOTWM_ROWS:
        ours_by_column = {column: cell_result(layout, row, column) for column in COLUMNS}
        if all(ours is None for ours in ours_by_column.values()):
            continue
        cells = []
        for column, ours in ours_by_column.items():
            peers = peers_by_column[column]
            if ours is None or not peers:
                cells.append("not run")
                continue
            best_row = max(peers, key=lambda peer: peers[peer]["pc_success"])
            best, mine = peers[best_row]["pc_success"], ours["pc_success"]
            ratio = "∞" if best == 0 and mine > 0 else "—" if best == 0 else f"{mine / best:.2f}x"
            missing = "" if len(peers) == len(EQUAL_BUDGET_PEERS) else ", the other not run"
            cells.append(f"{ratio} (best: {ROWS[best_row].split(' (')[0]} {best:.1f}%{missing})")
        lines.append(f"| {ROWS[row]} / best instruction-reading LeRobot policy | " + " | ".join(cells) + " |")
    return lines


def training_runs() -> dict[str, str]:
    """Training run -> label, in training order."""
    return {
        "savi": "SAVi",
        "savi_long_clips": "SAVi, fine-tuned on 8-frame clips",
        "world_model": "world model",
        **{row: f"action decoder, {ROWS[row]}" for row in SLOTWM_ROWS},
        **{row: ROWS[row] for row in BASELINE_ROWS},
    }


def speed_tables(layout: Layout, entries: list[dict]) -> list[str]:
    lines = [
        "Training: `s/step (logged)` is the mean of lerobot-train's `updt_s + data_s` over its log lines (the model "
        "update and the data loading); `wall s/step` is the whole command's wall time (start-up and checkpoints "
        "included, all resumed attempts added) over its steps.",
        "",
        "| training run | steps | batch | s/step (logged) | wall s | wall s/step |",
        "|---|---|---|---|---|---|",
    ]
    for run, label in training_runs().items():
        config = read_json(layout.checkpoint(run) / "train_config.json")
        wall = wall_seconds(entries, run)
        if config is None or wall is None:
            lines.append(f"| {label} | not run | | | | |")
            continue
        logged = logged_step_seconds(layout.log(run))
        logged_text = f"{statistics.mean(logged):.3f}" if logged else "no log line"
        lines.append(
            f"| {label} | {config['steps']} | {config['batch_size']} | {logged_text} | {wall:.0f} | "
            f"{wall / config['steps']:.3f} |"
        )
    imagine_wall = wall_seconds(entries, "imagine")
    if imagine_wall is not None:  # one pass, not steps: between the world model and the decoders
        lines.append(
            f"| the world model's rollouts, stored once (`slotwm-data imagine`) | | | | {imagine_wall:.0f} | |"
        )
    lines += [
        "",
        "Policies: `select_action` in milliseconds at batch 1, called the way lerobot-eval calls it (a real env "
        "observation through the policy's processors; the processors are not timed), measured by "
        "`slotwm-quality latency` after training. A chunking policy (DP, ACT) runs its model on one call "
        "in `chunk` and pops a queued action on the others: `max` is that model call, `mean` the cost per env step. "
        "Evaluation episodes/s is over all of the row's lerobot-eval runs (`eval_s` of each eval_info.json: the "
        "simulator, the policy and the 10 rendered videos per run).",
        "",
        "| policy | select_action mean ms | max ms | CPU mean ms | chunk | calls | eval episodes/s |",
        "|---|---|---|---|---|---|---|",
    ]
    for row, label in ROWS.items():
        timing = read_json(layout.latency(row))
        timing = None if timing is None else timing[0]  # `slotwm-quality latency` writes one summary per policy
        timing_cells = (
            "not run | | | |"
            if timing is None
            else f"{timing['wall_ms_mean']:.1f} | {timing['wall_ms_max']:.1f} | {timing['cpu_ms_mean']:.1f} | "
            f"{timing['chunk']} | {timing['calls']}"
        )
        results = [result for column in COLUMNS if (result := cell_result(layout, row, column)) is not None]
        seconds = sum(result["eval_s"] for result in results)
        episodes = sum(result["n_episodes"] for result in results)
        rate = f"{episodes / seconds:.3f} ({episodes} in {seconds:.0f} s)" if seconds > 0 else "not run"
        lines.append(f"| {label} | {timing_cells} | {rate} |")
    return lines


def quality_section(layout: Layout) -> list[str]:
    lines = []
    savi = read_json(layout.quality("savi") / "metrics.json")
    if savi is None:
        lines.append("SAVi quality: not run.")
    else:
        lines += [
            f"SAVi on {len(savi['seeds'])} held-out {savi['task']} episodes (seeds {savi['seeds'][0]}.., "
            f"{savi['frames_per_episode']} frames each; foreground = {savi['foreground']}):",
            "",
            "| FG-ARI | FG-ARI per frame | mBO | reconstruction PSNR dB |",
            "|---|---|---|---|",
            f"| {_number(savi.get('fg_ari'))} | {_number(savi.get('fg_ari_per_frame'))} | {_number(savi.get('mbo'))} "
            f"| {_number(savi.get('psnr'), 2)} |",
        ]
    world_model = read_json(layout.quality("world_model") / "metrics.json")
    lines.append("")
    if world_model is None:
        lines.append("World-model imagination: not run.")
    else:
        prediction, copy_last = world_model["mean"]["prediction"], world_model["mean"]["copy_last_frame"]
        per_step = world_model["per_step"]["prediction"]
        lines += [
            f"World model, {world_model['steps']}-step imagination from {world_model['history']} real frames on "
            f"{len(world_model['seeds'])} held-out episodes (mean over the steps; `copy last frame` is the "
            "nothing-moves baseline):",
            "",
            "| | PSNR dB | SSIM | slot MSE |",
            "|---|---|---|---|",
            f"| prediction | {_number(prediction.get('psnr'), 2)} | {_number(prediction.get('ssim'))} | "
            f"{_number(prediction.get('slot_mse'), 4)} |",
            f"| copy last frame | {_number(copy_last.get('psnr'), 2)} | {_number(copy_last.get('ssim'))} | "
            f"{_number(copy_last.get('slot_mse'), 4)} |",
            "",
            "PSNR per rollout step: " + ", ".join(_number(value, 1) for value in per_step.get("psnr", [])),
            "",
            *instruction_following_table(world_model.get("instruction_following")),
            f"![imagination]({layout.imagination_still.name})",
        ]
    return lines


def instruction_following_table(following: dict | None) -> list[str]:
    """Whether the imagination follows the words: the rollout under the episode's instruction against one under
    another instruction for the same scene (`slotwm-quality world-model`'s instruction_following)."""
    if following is None:
        return []
    lines = [
        "Instruction following (slot error of the rollout under the true instruction, under a counterfactual one, "
        "and of copying the last slots; gain = (counterfactual - true) / copy):",
        "",
        "| start | true | counterfactual | copy | true / counterfactual | gain | motion changed by the swap |",
        "|---|---|---|---|---|---|---|",
    ]
    for start in ("static_start", "moving_start"):
        scores = following[start]
        error = scores["slot_error"]
        lines.append(
            f"| {start.removesuffix('_start')} | {_number(error['true'], 4)} | {_number(error['counterfactual'], 4)} "
            f"| {_number(error['copy_last'], 4)} | {_number(scores['ratio_true_to_counterfactual'])} "
            f"| {_number(scores['instruction_gain'])} | {_number(scores['motion_change'])} |"
        )
    return [*lines, ""]


def _number(value, digits: int = 3) -> str:
    return "—" if value is None else f"{value:.{digits}f}"


def episodes_per_cell(layout: Layout) -> str:
    """What the cells' evaluations ran: one count, or each count with its cells (invocations may differ)."""
    cells: dict[int, int] = {}
    for row in ROWS:
        for column in COLUMNS:
            result = cell_result(layout, row, column)
            if result is not None:
                cells[result["n_episodes"]] = cells.get(result["n_episodes"], 0) + 1
    if not cells:
        return "no cell evaluated yet"
    if len(cells) == 1:
        return f"{next(iter(cells))} episodes per cell"
    counts = ", ".join(f"{count} cells of {episodes}" for episodes, count in sorted(cells.items(), reverse=True))
    return f"episodes per cell as each cell's (n=...) says ({counts})"


def action_noise_text(action_noise: float) -> str:
    if not action_noise:
        return "the oracle's actions executed as they are"
    return f"the oracle's actions executed with Gaussian noise ({action_noise} m std), recorded without it"


def setup_section(layout: Layout, settings: dict) -> list[str]:
    lines = [
        f"- demos: {settings['demos']} scripted-oracle block2block episodes, 4 blocks, 64x64, "
        f"{action_noise_text(settings.get('action_noise', 0.0))} (`{layout.demos}`); every policy trains on them "
        "(ours through SAVi's slots).",
        f"- evaluation: {episodes_per_cell(layout)}, seeds {settings['seed']}.. (the same first seed for every "
        f"cell), at most {settings['episode_length']} steps, the env stops at success; "
        f"`--eval.batch_size={settings['eval_batch_size']}`.",
    ]
    if settings.get("savi_flag"):
        lines.append(f"- SAVi variant, on every one of our stages: `{' '.join(settings['savi_flag'])}`.")
    for row in BASELINE_ROWS:
        plan = read_json(layout.baseline_plan(row))
        if plan is None:
            lines.append(f"- {ROWS[row]}: not trained.")
            continue
        if "multiple_of" in plan:
            source = plan.get("continued_from")
            going_on = f", going on from its run's last checkpoint ({source})" if source else ""
            lines.append(
                f"- {ROWS[row]}: {plan['steps']} steps, {budget_multiple(row)}x those of {ROWS[plan['multiple_of']]}"
                f"{going_on}. Flags: `{' '.join(plan['flags'])}`."
            )
            continue
        if plan["budget_from"] == "--baseline-steps":
            lines.append(
                f"- {ROWS[row]}: {plan['steps']} steps, given by --baseline-steps (an earlier run's plan, no probe "
                f"here). Flags: `{' '.join(plan['flags'])}`."
            )
            continue
        lines.append(
            f"- {ROWS[row]}: {plan['steps']} steps = a budget of {plan['budget_s']:.0f} s ({plan['budget_from']}) "
            f"minus the probe's start-up {plan['probe_startup_s']:.0f} s, at {plan['probe_step_s']:.3f} s/step "
            f"(median of {plan['probe_logged_steps']} logged steps of a {plan['probe_steps']}-step lerobot-train "
            f"probe, its first step left out). Flags: `{' '.join(plan['flags'])}`."
        )
    lines += [
        "- Baseline choices: no pretrained backbone can be downloaded, so both ResNet-18 backbones start from "
        "scratch (`pretrained_backbone_weights=null`; DP then uses group norm, as the Diffusion Policy paper does "
        "without pretraining). DP crops 56x56 of the 64x64 images (random when training, centre when acting) and "
        "samples with DDIM in 10 steps (a tenth of the U-Net calls of LeRobot's default, 100 DDPM steps, which "
        "would make every DP evaluation about 10x longer); its horizon 16 / 8 executed actions are the Diffusion "
        "Policy paper's for 10 Hz Push-T (LeRobot's 64 / 32 would run longer open loop than a whole demo, about "
        "21 steps). ACT predicts 20 actions (2 s, as the ACT paper's 100 at 50 Hz) and executes 10. Otherwise "
        f"LeRobot's defaults, batch size {settings['baseline_batch_size']}. Both read the instruction as its frozen "
        "sentence embedding in `observation.environment_state` (the demos collected with `--instruction-state`, "
        "evaluated with `--env.instruction_state=true`); the chance-level rows read no instruction, and with 4 "
        "blocks, which block to push is only in the instruction, so they can only guess it from the first frames.",
    ]
    return lines


def machine_section(layout: Layout) -> list[str]:
    machine = read_json(layout.machine)
    if machine is None:
        return ["not recorded"]
    lines = [
        f"- {machine['nproc']} CPUs usable (`nproc`), {machine['cpu_model']}; OMP_NUM_THREADS="
        f"{machine['omp_num_threads']}, OMP_WAIT_POLICY={machine['omp_wait_policy']}.",
        "- runs of the script (load average over 1 / 5 / 15 min at its start and end; the machine may be shared, "
        "so read the times with the load):",
    ]
    for run in machine["runs"]:
        end = f"{run['end']} ({run['status']})" if "end" in run else "no end recorded (still running, or killed)"
        load_end = " / ".join(f"{value:.2f}" for value in run["loadavg_end"]) if run.get("loadavg_end") else "—"
        packages = ", ".join(f"{name} {version}" for name, version in run.get("packages", {}).items())
        lines.append(
            f"  - {run['start']} -> {end}: load {' / '.join(f'{value:.2f}' for value in run['loadavg_start'])} "
            f"-> {load_end}; `{shlex.join(run['argv'])}`" + (f"; {packages}" if packages else "")
        )
    return lines


def commands_section(entries: list[dict]) -> list[str]:
    lines = ["Every attempt, in order (`resumed` continued from a checkpoint of the attempt before):", "", "```"]
    for entry in entries:
        note = ", resumed" if entry["resumed"] else ""
        lines.append(
            f"# {entry['step']}: {entry['status']}{note}, {entry['seconds']:.0f} s, started {entry['started']}"
        )
        lines.append(shlex.join(entry["command"]))
    lines.append("```")
    return lines


def write_report(layout: Layout) -> Path:
    """RESULTS.md, the success-vs-threshold plot and the imagination still, from what --out holds now."""
    settings = read_json(layout.out / "settings.json")
    if settings is None:
        raise FileNotFoundError(f"{layout.out / 'settings.json'} is missing: is --out a slotwm-reproduce folder?")
    entries = ledger_entries(layout)
    imagination = layout.quality("world_model") / "imagination.png"
    if imagination.exists():
        shutil.copyfile(imagination, layout.imagination_still)
    draw_success_vs_threshold(layout, layout.plot)
    sections = [
        "# Table 1 of the paper, reproduced on a CPU",
        "",
        "Written by `slotwm-reproduce` (rerun `slotwm-reproduce-report "
        f"--out {layout.out}` to rewrite it). Success rates in %, (n=...) episodes per cell; a cell shows `not run` "
        "until its evaluation has finished.",
        "",
        "## Machine",
        "",
        *machine_section(layout),
        "",
        "## Setup",
        "",
        *setup_section(layout, settings),
        "",
        "## Slots and imagination",
        "",
        *quality_section(layout),
        "",
        "## Success rates (this run)",
        "",
        *success_table(layout),
        "",
        "## The paper's numbers",
        "",
        "200 episodes per cell in Google's Language-Table simulator (ours: a PyBullet re-implementation); the paper "
        "gives the future-step ablations at 0.05 only. The paper trains on Language-Table's 7,000 human-teleoperated "
        "simulated block2block episodes (at least 50 steps each) with the paper's sizes on GPUs, and its SAVi is "
        "unconditional; this run uses configs/cpu/ and the oracle demos above.",
        "",
        *paper_table(),
        "",
        "## Ours against the best LeRobot policy",
        "",
        *ratio_table(layout),
        "",
        f"![success against threshold]({layout.plot.name})",
        "",
        "## Speed (measured in this run)",
        "",
        *speed_tables(layout, entries),
        "",
        "## Commands",
        "",
        *commands_section(entries),
        "",
    ]
    layout.results.write_text("\n".join(sections))
    return layout.results


# --- the plot ---------------------------------------------------------------------------------------------------------

PLOT_COLOURS = {
    "ours": (214, 39, 40),
    "no_world_model": (148, 103, 189),
    "future_1": (255, 127, 14),
    "future_5": (44, 160, 44),
    "diffusion": (31, 119, 180),
    "act": (140, 86, 75),
    "diffusion_3x": (23, 190, 207),
    "act_3x": (227, 119, 194),
    "diffusion_blind": (158, 202, 225),
    "act_blind": (196, 156, 148),
}
PAPER_COLOUR = (150, 150, 150)


def draw_success_vs_threshold(layout: Layout, path: Path) -> None:
    """Success of each row at the three thresholds of the seen task, one line per row (PIL: no matplotlib here)."""
    width, height = 1000, 520
    left, right, top, bottom = 70, 420, 40, 60  # the legend sits right of the plot area
    image = Image.new("RGB", (width, height), "white")
    draw = ImageDraw.Draw(image)
    font = ImageFont.load_default(size=14)
    plot_width, plot_height = width - left - right, height - top - bottom
    thresholds = [COLUMNS[column].success_threshold for column in THRESHOLD_COLUMNS]

    def x_of(threshold: float) -> float:
        low, high = thresholds[0] - 0.01, thresholds[-1] + 0.01
        return left + (threshold - low) / (high - low) * plot_width

    def y_of(success: float) -> float:
        return top + (1 - success / 100) * plot_height

    draw.text((left, 10), "Success on block2block (seen blocks) against the success threshold", fill="black", font=font)
    for success in range(0, 101, 20):
        y = y_of(success)
        draw.line((left, y, left + plot_width, y), fill=(230, 230, 230))
        draw.line((left - 5, y, left, y), fill="black")
        draw.text((left - 10, y), f"{success}%", fill="black", font=font, anchor="rm")
    for threshold in thresholds:
        x = x_of(threshold)
        draw.line((x, top + plot_height, x, top + plot_height + 5), fill="black")
        draw.text((x, top + plot_height + 8), f"{threshold:g} m", fill="black", font=font, anchor="mt")
    draw.text((left + plot_width / 2, height - 18), "success threshold", fill="black", font=font, anchor="mm")
    draw.rectangle((left, top, left + plot_width, top + plot_height), outline="black")  # over the grid lines

    series = [(ROWS[row], PLOT_COLOURS[row], _row_points(layout, row, thresholds), False) for row in ROWS]
    paper_points = [
        (threshold, PAPER["ours"][column]) for threshold, column in zip(thresholds, THRESHOLD_COLUMNS, strict=True)
    ]
    series.append(("ours in the paper", PAPER_COLOUR, paper_points, True))
    legend_x, legend_y = left + plot_width + 20, top
    for label, colour, points, dashed in series:
        _draw_series(draw, [(x_of(threshold), y_of(success)) for threshold, success in points], colour, dashed)
        _draw_series(draw, [(legend_x, legend_y + 8), (legend_x + 30, legend_y + 8)], colour, dashed, markers=False)
        text = label if points else f"{label}: not run"
        draw.text((legend_x + 38, legend_y), text, fill="black" if points else (120, 120, 120), font=font)
        legend_y += 24
    image.save(path)


def _row_points(layout: Layout, row: str, thresholds: list[float]) -> list[tuple[float, float]]:
    points = []
    for threshold, column in zip(thresholds, THRESHOLD_COLUMNS, strict=True):
        result = cell_result(layout, row, column)
        if result is not None:
            points.append((threshold, result["pc_success"]))
    return points


def _draw_series(draw, points, colour, dashed: bool, markers: bool = True) -> None:
    for (x0, y0), (x1, y1) in itertools.pairwise(points):
        pieces = 12 if dashed else 1
        for piece in range(0, pieces, 2 if dashed else 1):
            start, end = piece / pieces, (piece + 1) / pieces
            draw.line((x0 + (x1 - x0) * start, y0 + (y1 - y0) * start, x0 + (x1 - x0) * end, y0 + (y1 - y0) * end),
                      fill=colour, width=3)  # fmt: skip
    if markers:
        for x, y in points:
            draw.ellipse((x - 4, y - 4, x + 4, y + 4), fill=colour)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("outputs/reproduce"), help="slotwm-reproduce's --out")
    args = parser.parse_args(argv)
    print(f"wrote {write_report(Layout(args.out))}")


if __name__ == "__main__":
    main()
