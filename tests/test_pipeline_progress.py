"""The demo's line per stage: what is left, scaled by how fast this machine ran the stages so far."""

import sys

from lerobot_slotwm.pipeline.progress import StageClock


def test_the_estimate_of_what_is_left_scales_with_the_measured_speed(capsys):
    clock = StageClock({"a": 60, "b": 120, "c": 240})
    assert clock.seconds_left() == 420  # nothing measured yet: the expected times
    clock.record("a", 120)  # this machine runs at half the expected speed
    assert clock.seconds_left() == 2 * (120 + 240)
    assert "1/3 stages done (a: 120 s); about 12 min left" in capsys.readouterr().out
    clock.record("b", None)  # skipped (its result existed): tells nothing about the speed
    assert clock.seconds_left() == 2 * 240
    assert "2/3 stages done (b: already done)" in capsys.readouterr().out


def test_a_stage_whose_result_exists_is_not_run_again(tmp_path, capsys):
    done = tmp_path / "done"
    clock = StageClock({"write": 1})
    clock.run("write", done, [sys.executable, "-c", f"open({str(done)!r}, 'w').close()"])
    assert done.exists() and clock.finished.keys() == {"write"}
    done.write_text("kept")
    clock.run("write", done, [sys.executable, "-c", f"open({str(done)!r}, 'w').close()"])
    assert done.read_text() == "kept" and clock.skipped == {"write"}


def test_the_demos_expected_stage_times_scale_with_its_work_above_each_commands_start_up():
    from lerobot_slotwm.pipeline.demo import (
        COMMAND_START_SECONDS,
        MEASURED_AT,
        QUIET_HOST_SECONDS,
        expected_seconds,
        parse_args,
    )

    measured_sizes = parse_args([f"--{option.replace('_', '-')}={value}" for option, value in MEASURED_AT.items()])
    assert expected_seconds(measured_sizes, draws_empty_scene=True) == QUIET_HOST_SECONDS
    small = expected_seconds(parse_args(["--savi-steps=2", "--eval-episodes=40"]), draws_empty_scene=False)
    assert COMMAND_START_SECONDS < small["3. train SAVi"] < 16
    eval_work = QUIET_HOST_SECONDS["7. lerobot-eval"] - COMMAND_START_SECONDS
    assert small["7. lerobot-eval"] == COMMAND_START_SECONDS + eval_work * 40 / MEASURED_AT["eval_episodes"]
    assert "3. the empty scene" not in small
    shipped = expected_seconds(parse_args([]), draws_empty_scene=True)  # the default: the packaged SAVi
    assert "3. train SAVi" not in shipped and "3. the empty scene" not in shipped and "4. extract slots" in shipped
