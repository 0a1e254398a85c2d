"""`lerobot-eval --env.type=language_table` with a real LeRobot policy (ACT, random weights, no downloads).

Runs LeRobot's own eval command as a user would, with the asynchronous vector env: it builds each env in a
forkserver worker, which must find our simulator without a gym registration. (The synchronous vector env runs in
tests/test_pipeline_cli.py, with our policy.)
"""

import json
import os

import pytest
from tiny_models import save_tiny_act

from lerobot_slotwm.env_config import LanguageTableEnvConfig

SIZE = 64


@pytest.fixture(scope="module")
def act_checkpoint(tmp_path_factory):
    """A small ACT saved like a lerobot-train checkpoint (config, weights, processors)."""
    return save_tiny_act(tmp_path_factory.mktemp("act") / "pretrained_model", SIZE, SIZE)


def run_lerobot_eval(commands, checkpoint, output_dir, *extra):
    command = [
        "lerobot-eval",
        f"--policy.path={checkpoint}",
        "--policy.device=cpu",
        "--env.type=language_table",
        "--env.task=block2block",
        "--env.blocks=4",  # a value that YAML reads as a number: it must still reach the config as the string
        f"--env.observation_height={SIZE}",
        f"--env.observation_width={SIZE}",
        "--env.episode_length=4",
        "--eval.n_episodes=2",
        "--eval.batch_size=2",
        f"--output_dir={output_dir}",
        *extra,
    ]
    result = commands.run(command)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-5000:]
    return json.loads((output_dir / "eval_info.json").read_text())


def test_lerobot_eval_runs_act_on_language_table_in_worker_processes(act_checkpoint, tmp_path, commands):
    info = run_lerobot_eval(commands, act_checkpoint, tmp_path / "eval", "--eval.use_async_envs=true")
    overall = info["overall"]
    assert overall["n_episodes"] == 2
    # 4 steps of a random policy cannot push a block 6+ cm onto another: both episodes fail.
    assert overall["pc_success"] == 0.0
    assert info["per_group"]["language_table"]["n_episodes"] == 2
    # lerobot-eval renders videos through env.render(): they must exist.
    assert overall["video_paths"] and all(os.path.getsize(path) > 0 for path in overall["video_paths"])


def test_env_config_rejects_unknown_task_and_block_set():
    with pytest.raises(ValueError, match="block2block"):
        LanguageTableEnvConfig(task="block2nowhere")
    with pytest.raises(ValueError, match="'4'"):
        LanguageTableEnvConfig(blocks="17")


def test_env_config_features_match_what_lerobot_maps():
    from lerobot.envs.utils import env_to_policy_features

    features = env_to_policy_features(LanguageTableEnvConfig(observation_height=96, observation_width=128))
    assert features["observation.images.rgb"].shape == (3, 96, 128)
    assert features["observation.state"].shape == (4,)
    assert features["action"].shape == (2,)
    # Simulator state only when asked for: by default the policy sees what a real robot gives.
    assert "observation.object_locations" not in features
    asked = env_to_policy_features(LanguageTableEnvConfig(blocks="8", object_locations=True))
    assert asked["observation.object_locations"].shape == (9, 2)


def test_a_policy_that_reads_object_locations_needs_the_env_flag_and_gets_them_from_the_worker():
    from lerobot.configs import FeatureType, PolicyFeature

    wanted = {"observation.object_locations": PolicyFeature(type=FeatureType.STATE, shape=(5, 2))}
    with pytest.raises(
        ValueError, match=r"reads observation.object_locations \(simulator state.*--env.object_locations=true"
    ):
        LanguageTableEnvConfig().check_policy_inputs(wanted)
    config = LanguageTableEnvConfig(object_locations=True, observation_height=32, observation_width=32)
    config.check_policy_inputs(wanted)
    # ACT and Diffusion Policy trained on our demos list them among their inputs but never read them.
    for lerobot_policy in ("act", "diffusion"):
        LanguageTableEnvConfig().check_policy_inputs(wanted, lerobot_policy)
    with pytest.raises(ValueError, match="--env.object_locations=true"):
        LanguageTableEnvConfig().check_policy_inputs(wanted, "slotwm")
    for asked, env_config in (
        (False, LanguageTableEnvConfig(observation_height=32, observation_width=32)),
        (True, config),
    ):
        envs = env_config.create_envs(n_envs=1)["language_table"][0]
        try:
            observation, _ = envs.reset(seed=0)
        finally:
            envs.close()
        assert ("object_locations" in observation) == asked
        assert set(observation) - {"object_locations"} == {"pixels", "agent_pos"}


def test_latency_times_a_chunking_policys_model_call_apart_from_its_queued_actions(act_checkpoint, tmp_path, capsys):
    from lerobot_slotwm.quality.cli import main

    out = tmp_path / "latency" / "act.json"
    assert main(["latency", f"--policy={act_checkpoint}", "--rounds=2", "--calls-per-round=3", f"--out={out}"]) == 0
    (summary,) = json.loads(out.read_text())
    assert summary["type"] == "act" and summary["chunk"] == 5
    assert summary["calls"] == 2 * 5  # each round is whole chunks: 3 calls round up to 5
    # Every 5th call runs the model; the others pop a queued action.
    assert summary["model_call_ms_mean"] > summary["wall_ms_median"] > 0


def test_latency_refuses_a_folder_without_a_policy_and_writes_nothing(tmp_path, capsys):
    from lerobot_slotwm.quality.cli import main

    out = tmp_path / "latency.json"
    assert main(["latency", f"--policy={tmp_path}", f"--out={out}"]) == 1
    assert f"--policy {tmp_path} has no config.json" in capsys.readouterr().err
    assert not out.exists()


def test_lerobot_eval_refuses_an_unknown_task_in_one_line(act_checkpoint, tmp_path, commands):
    """A wrong --env.task ends in the parser's one-line error naming the flag and its choices."""
    command = [
        "lerobot-eval",
        f"--policy.path={act_checkpoint}",
        "--env.type=language_table",
        "--env.task=block2nowhere",
    ]
    result = commands.run([*command, f"--output_dir={tmp_path / 'eval'}"])
    assert result.returncode == 2, result.stderr[-3000:]
    assert "Traceback" not in result.stderr
    last_line = result.stderr.strip().splitlines()[-1]
    assert "argument --env.task: invalid choice: 'block2nowhere' (choose from 'block2block', 'block2pole'" in last_line
    assert not (tmp_path / "eval").exists()
