"""The plan of `make reproduce` / `make recipe` (`slotwm-reproduce --dry-run`: the commands, none run), in-process."""

import contextlib
import importlib.metadata
import io
import json
from pathlib import Path

import pytest

from lerobot_slotwm.pipeline.report import Layout, machine_section
from lerobot_slotwm.pipeline.reproduce import cli, main, parse_args, recorded_run


def planned_commands(out: Path, *flags: str) -> list[str]:
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        main([f"--out={out}", "--dry-run", "--columns", "seen_0.05", *flags])
    return [line for line in printed.getvalue().splitlines() if line.startswith("[reproduce]")]


def decoder_command(commands: list[str], row_title: str) -> str:
    (command,) = [line for line in commands if f"train the action decoder, {row_title}" in line]
    return command


def test_the_no_world_model_row_alone_skips_imagine_and_trains_on_the_slots(tmp_path):
    commands = planned_commands(tmp_path, "--rows", "no_world_model", "--action-decoder-steps", "30000")
    assert not [line for line in commands if "imagine" in line]
    decoder = decoder_command(commands, "ours w/o world model")
    assert f"--dataset.root={tmp_path / 'data' / 'slots'} " in decoder
    # 30,000 steps at the config's save_freq (1,000) would write 30 checkpoints: at most ~10 per run.
    assert "--save_freq=3000 " in decoder and "--steps=30000" in decoder


def test_rows_with_future_steps_read_the_stored_rollouts(tmp_path):
    commands = planned_commands(tmp_path, "--rows", "ours", "no_world_model")
    assert len([line for line in commands if "slotwm-data imagine" in line]) == 1
    imagined = tmp_path / "data" / "imagined"
    assert f"--dataset.root={imagined} " in decoder_command(commands, "ours (")
    assert f"--dataset.root={tmp_path / 'data' / 'slots'} " in decoder_command(commands, "ours w/o world model")


def test_the_rows_differ_only_in_the_future_steps_their_decoder_reads(tmp_path):
    # The paper's ablation: if the row without the world model alone read the instruction token, the rows with
    # future steps would lose to it by that token, not by the world model.
    commands = planned_commands(tmp_path, "--rows", "ours", "no_world_model", "future_1", "future_5")
    titles = {"ours (": 10, "ours w/o world model": 0, "1 future step": 1, "5 future steps": 5}
    varying = ("--policy.action_decoder.num_future=", "--output_dir=", "--dataset.")
    rest = set()
    for title, num_future in titles.items():
        flags = decoder_command(commands, title).split(": ", 1)[1].split()
        assert f"--policy.action_decoder.num_future={num_future}" in flags, title
        rest.add(" ".join(flag for flag in flags if not flag.startswith(varying)))
    assert len(rest) == 1, rest


def test_a_decoder_flag_that_drops_the_future_steps_also_drops_imagine(tmp_path):
    flag = "--decoder-flag=--policy.action_decoder.num_future=0"
    commands = planned_commands(tmp_path, "--rows", "ours", flag)
    assert not [line for line in commands if "imagine" in line]
    assert f"--dataset.root={tmp_path / 'data' / 'slots'} " in decoder_command(commands, "ours (")


def test_evaluations_step_their_envs_in_worker_processes_unless_told_not_to(tmp_path):
    def eval_commands(*flags: str) -> list[str]:
        commands = planned_commands(tmp_path, "--rows", "no_world_model", *flags)
        return [line for line in commands if "lerobot-eval" in line]

    (default,) = eval_commands()
    assert "--eval.use_async_envs=true " in default
    (synchronous,) = eval_commands("--no-async-envs")
    assert "--eval.use_async_envs=false " in synchronous


def test_no_fine_tune_steps_skip_the_fine_tune_and_every_later_step_takes_the_first_savi(tmp_path):
    first_savi = tmp_path / "train" / "savi" / "checkpoints" / "last" / "pretrained_model"
    commands = planned_commands(tmp_path, "--rows", "no_world_model", "--savi-long-clips-steps", "0")
    assert not [line for line in commands if "savi_long_clips" in line]
    (extract,) = [line for line in commands if "slotwm-data extract-slots" in line]
    assert f"--savi={first_savi} " in extract
    (quality,) = [line for line in commands if "slotwm-quality savi" in line]
    assert f"--checkpoint={first_savi} " in quality
    (world_model,) = [line for line in commands if "train the world model" in line]
    assert f"--policy.init_from={first_savi} " in world_model
    # By default the fine-tuned SAVi is the one they take.
    (extract,) = [line for line in planned_commands(tmp_path, "--rows", "no_world_model") if "extract-slots" in line]
    assert "--savi=" + str(tmp_path / "train" / "savi_long_clips" / "checkpoints" / "last") in extract


def test_savi_threads_reach_savis_training_and_fine_tune_only(tmp_path):
    commands = planned_commands(tmp_path, "--rows", "no_world_model", "--savi-threads", "2")
    threaded = [line for line in commands if "env OMP_NUM_THREADS=2 " in line]
    assert [line.split(":")[0] for line in threaded] == [
        "[reproduce] 2. train SAVi",
        "[reproduce] 2. fine-tune SAVi on longer clips",
    ]
    assert all("OMP_NUM_THREADS" not in line for line in planned_commands(tmp_path, "--rows", "no_world_model"))


def test_negative_fine_tune_steps_are_refused_by_name(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        parse_args([f"--out={tmp_path}", "--dry-run", "--savi-long-clips-steps", "-1"])
    assert exit_info.value.code == 2
    assert "--savi-long-clips-steps must be at least 0, got -1" in capsys.readouterr().err


def test_the_report_names_the_installed_torch_of_each_recorded_run(tmp_path):
    # The same settings gave other digits under another install, so each run records its packages.
    layout = Layout(tmp_path)
    with recorded_run(layout):
        pass
    (run_line,) = [line for line in machine_section(layout) if "(finished)" in line]
    assert f"torch {importlib.metadata.version('torch')}" in run_line


def test_the_recipes_savi_reads_pixels_only_from_its_background_estimate_to_the_evaluation(tmp_path):
    commands = planned_commands(tmp_path, "--rows", "no_world_model")  # configs/cpu/: first_slots_from_pixels
    background = tmp_path / "data" / "background.png"
    (estimate,) = [line for line in commands if "slotwm-data background" in line]
    assert f"--dataset-root={tmp_path / 'data' / 'demos'} --out={background}" in estimate
    assert not [line for line in commands if "empty-scene" in line or "object_locations" in line]
    with_picture = [line for line in commands if f"--policy.background_image={background} " in line]
    assert [line.split(":")[0] for line in with_picture] == ["[reproduce] 2. train SAVi"]  # later ones load it
    # The variant started from the simulator's object locations renders the empty scene and evaluates with them.
    given = planned_commands(
        tmp_path, "--rows", "no_world_model", "--savi-flag=--policy.savi.first_slots_from_pixels=false"
    )
    (render,) = [line for line in given if "slotwm-data empty-scene" in line]
    assert f"--out={background} --image-size 64 64" in render
    (evaluation,) = [line for line in given if "lerobot-eval" in line]
    assert "--env.object_locations=true" in evaluation
    off = [
        "--savi-flag=--policy.savi.static_slot_background=false",
        "--savi-flag=--policy.savi.foreground_loss_weight=0",
        "--savi-flag=--policy.savi.first_slots_from_pixels=false",
    ]
    commands = planned_commands(tmp_path, "--rows", "no_world_model", *off)
    assert not [line for line in commands if "slotwm-data background" in line or "background_image" in line]


def test_the_lerobot_baselines_read_the_instruction_unless_they_are_the_chance_level(tmp_path):
    flags = ["--baseline-steps", "act=300", "--baseline-steps", "act_blind=300"]
    commands = planned_commands(tmp_path, "--rows", "act", "act_blind", *flags)
    instruction_demos = tmp_path / "data" / "demos_instruction_state"
    (collect,) = [line for line in commands if "--instruction-state" in line]
    assert "slotwm-data collect" in collect and f"--root={instruction_demos}" in collect
    (reading, blind) = [line for line in commands if "7. train ACT" in line]
    assert f"--dataset.root={instruction_demos} " in reading and "reads the instruction" in reading
    assert f"--dataset.root={tmp_path / 'data' / 'demos'} " in blind and "chance level" in blind
    evaluations = [line for line in commands if "lerobot-eval" in line]
    assert ["--env.instruction_state=true" in line for line in evaluations] == [True, False]
    # Only the chance level asked for: no second collection.
    assert not [
        line for line in planned_commands(tmp_path, "--rows", "act_blind", *flags) if "--instruction-state" in line
    ]


def test_given_baseline_steps_train_without_a_probe_or_our_stages(tmp_path):
    # A new machine has no checkpoints of an earlier run: --baseline-steps repeats its plan.
    commands = planned_commands(tmp_path, "--rows", "act", "--baseline-steps", "act=300")
    assert not [line for line in commands if "probe" in line or "train SAVi" in line]
    # ACT reading the instruction trains on the instruction's demos alone: the plain ones are not collected.
    (collect,) = [line for line in commands if "slotwm-data collect" in line]
    assert "--instruction-state" in collect
    with_ours = planned_commands(tmp_path, "--rows", "act", "no_world_model", "--baseline-steps", "act=300")
    assert len([line for line in with_ours if "slotwm-data collect" in line]) == 2
    (train,) = [line for line in commands if "7. train ACT" in line]
    assert "--steps=300" in train and "--save_freq=100 " in train


def test_baseline_steps_that_contradict_an_existing_plan_are_refused_naming_the_file(tmp_path):
    plan = tmp_path / "baselines" / "act_steps.json"
    plan.parent.mkdir()
    plan.write_text('{"steps": 100, "budget_from": "--baseline-minutes", "flags": []}\n')
    flags = ["--dry-run", "--rows", "act", "--baseline-steps", "act=300"]
    with pytest.raises(SystemExit) as exit_info:
        cli([f"--out={tmp_path}", *flags])
    assert f"{plan} plans 100 steps for act, --baseline-steps gives 300" in str(exit_info.value.code)


def test_malformed_baseline_steps_are_refused_by_flag(tmp_path, capsys):
    for value in ("act=0", "sac=100", "act", "act_3x=900"):
        with pytest.raises(SystemExit) as exit_info:
            parse_args([f"--out={tmp_path}", "--baseline-steps", value])
        assert exit_info.value.code == 2
        rows = "['diffusion', 'act', 'diffusion_blind', 'act_blind']"
        expected = f"--baseline-steps takes ROW=STEPS with ROW in {rows} and STEPS >= 1, got {value!r}"
        assert expected in capsys.readouterr().err


def test_the_report_shows_whether_the_imagination_follows_the_instruction_per_start():
    from lerobot_slotwm.pipeline.report import instruction_following_table

    def start(true, counterfactual, copy):
        return {
            "slot_error": {"true": true, "counterfactual": counterfactual, "copy_last": copy},
            "ratio_true_to_counterfactual": true / counterfactual,
            "instruction_gain": (counterfactual - true) / copy,
            "motion_change": 0.25,
        }

    table = instruction_following_table({"static_start": start(0.01, 0.02, 0.04), "moving_start": start(1, 1, 2)})
    assert "| static | 0.0100 | 0.0200 | 0.0400 | 0.500 | 0.250 | 0.250 |" in table
    assert "| moving | 1.0000 | 1.0000 | 2.0000 | 1.000 | 0.000 | 0.250 |" in table
    assert instruction_following_table(None) == []  # a world-model report written before the measure existed


def test_the_longer_budget_trains_3x_the_steps_and_saves_at_each_budget(tmp_path):
    commands = planned_commands(tmp_path, "--rows", "act", "act_3x", "--baseline-steps", "act=300")
    one, longer = [line for line in commands if "7. train ACT" in line]
    assert "--steps=300" in one and "--steps=900" in longer and "--save_freq=300 " in longer
    act_3x = tmp_path / "train" / "act_3x" / "checkpoints" / "last" / "pretrained_model"
    assert f"--policy.path={act_3x} " in [line for line in commands if "lerobot-eval" in line][1]
    commands = planned_commands(tmp_path, "--rows", "diffusion_3x", "--baseline-steps", "diffusion=100")
    (longer,) = [line for line in commands if "7. train Diffusion" in line]
    assert "--steps=300" in longer and "--policy.scheduler_warmup_steps=15 " in longer


def test_acts_longer_run_goes_on_from_its_finished_run_and_diffusions_starts_afresh(tmp_path):
    from lerobot_slotwm.pipeline.commands import train_command
    from lerobot_slotwm.pipeline.reproduce import Experiment, learning_rate_is_constant

    experiment = Experiment(parse_args([f"--out={tmp_path}", "--rows", "act", "act_3x", "--baseline-steps", "act=300"]))
    layout = experiment.layout
    model = layout.train_dir("act") / "checkpoints" / "000300" / "pretrained_model"
    model.mkdir(parents=True)
    (model / "model.safetensors").write_text("act")
    experiment.baseline_steps("act_3x")
    experiment.continue_one_budget_run("act_3x")
    resumed = layout.train_dir("act_3x") / "checkpoints" / "last" / "pretrained_model" / "model.safetensors"
    assert resumed.read_text() == "act"
    assert "--resume=true" in train_command(layout.train_dir("act_3x"), None)
    plan = json.loads(layout.baseline_plan("act_3x").read_text())
    assert plan["steps"] == 900 and plan["continued_from"].endswith("act/checkpoints/000300")
    # Diffusion Policy's learning rate decays over its run: its 3x run cannot go on from a finished one.
    assert not learning_rate_is_constant("diffusion")


def test_each_of_our_rows_is_divided_by_the_best_peer_of_the_same_budget(tmp_path):
    from lerobot_slotwm.pipeline.report import ratio_table

    layout = Layout(tmp_path)
    for row, success in {"no_world_model": 50.0, "act": 20.0, "diffusion": 25.0, "act_3x": 40.0}.items():
        info = layout.eval_dir(row, "seen_0.05") / "eval_info.json"
        info.parent.mkdir(parents=True)
        info.write_text(json.dumps({"overall": {"pc_success": success}}))
    (line,) = [line for line in ratio_table(layout) if "ours w/o world model" in line]
    assert "| 2.00x (best: Diffusion Policy 25.0%) | not run |" in line  # not the 3x row's 40 %
    assert not [line for line in ratio_table(layout) if line.startswith("| ours (10 future steps)")]
