"""The instruction as `observation.environment_state`: written by collect and convert, returned by
`--env.type=language_table`, read by an unchanged LeRobot ACT under lerobot-eval; and the two ways to get it wrong."""

import json

import numpy as np
import pytest
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.utils.constants import OBS_ENV_STATE
from rlds_fixture import make_episode, write_rlds_dataset
from tiny_models import save_tiny_act

from dataset_tools.cli import main
from dataset_tools.collect import collect
from dataset_tools.writer import OutputTarget
from lerobot_slotwm.env_config import LanguageTableEnvConfig
from lerobot_slotwm.instruction_state import ENV_STATE_KEY
from lerobot_slotwm.nn.text_encoder import FrozenTextEncoder

H, W = 24, 32
TINY_BERT_DIM = 12  # tests/tiny_models.py


def load(root, repo_id="test/instruction_state"):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset(repo_id, root=root)


def env_config(text_encoder, **overrides):
    return LanguageTableEnvConfig(
        observation_height=H, observation_width=W, instruction_state=True, text_encoder=text_encoder, **overrides
    )


@pytest.fixture(scope="module")
def collected(tmp_path_factory, tiny_bert):
    """Two short oracle episodes whose instructions differ (seeds 0 and 1)."""
    root = tmp_path_factory.mktemp("collect") / "oracle"
    collect(
        OutputTarget("test/instruction_state", root),
        episodes=2,
        image_size=(H, W),
        workers=0,
        use_videos=False,
        max_steps=3,
        keep_failures=True,
        instruction_state=tiny_bert,
    )
    return load(root)


def first_frames(dataset):
    """(episode seed, task, environment_state) of each episode's first frame."""
    rows = []
    for episode in range(dataset.meta.total_episodes):
        index = dataset.meta.episodes[episode]["dataset_from_index"]
        item = dataset[index]
        rows.append((int(item["episode_seed"]), item["task"], item[OBS_ENV_STATE].numpy()))
    return rows


def test_collect_writes_each_frames_instruction_embedding(collected, tiny_bert):
    feature = collected.meta.features[OBS_ENV_STATE]
    assert feature["dtype"] == "float32" and tuple(feature["shape"]) == (TINY_BERT_DIM,)
    assert len(feature["names"]) == TINY_BERT_DIM and tiny_bert in feature["names"][0]
    encoder = FrozenTextEncoder(tiny_bert)
    (_, task_a, state_a), (_, task_b, state_b) = first_frames(collected)
    assert task_a != task_b and not np.array_equal(state_a, state_b)  # the vector follows the instruction
    for index in range(len(collected)):
        item = collected[index]
        np.testing.assert_array_equal(item[OBS_ENV_STATE].numpy(), encoder.encode([item["task"]])[0].numpy())


def test_env_workers_return_the_vector_collect_wrote_for_the_same_episode(collected, tiny_bert):
    """Each forkserver worker loads the encoder itself, by name, and gets the bits collect wrote."""
    from lerobot.envs.utils import env_to_policy_features, preprocess_observation

    config = env_config(tiny_bert)
    assert env_to_policy_features(config)[OBS_ENV_STATE] == PolicyFeature(FeatureType.ENV, (TINY_BERT_DIM,))
    seeds, tasks, written = zip(*first_frames(collected), strict=True)
    assert seeds == (0, 1)  # what env i of a vector env reset with seed 0 gets
    env = config.create_envs(n_envs=2, use_async_envs=True)["language_table"][0]
    try:
        observation, _ = env.reset(seed=0)
        assert env.call("task_description") == tasks
        np.testing.assert_array_equal(observation["environment_state"], np.stack(written))  # bit for bit
        observation, *_ = env.step(np.zeros((2, 2), dtype=np.float32))
        np.testing.assert_array_equal(preprocess_observation(observation)[OBS_ENV_STATE].numpy(), np.stack(written))
    finally:
        env.close()
    assert "environment_state" not in env_to_policy_features(LanguageTableEnvConfig())  # off by default


def test_convert_writes_the_embedding_of_each_frames_instruction(tmp_path, tiny_bert):
    episodes = [make_episode(4, H, W, seed=0, instruction="push the red moon to the blue cube")]
    episodes.append(make_episode(3, H, W, seed=1, instruction="slide the green star left"))
    source = write_rlds_dataset(tmp_path / "tfds", {"train": episodes}, num_shards=1)
    root = tmp_path / "converted"
    flags = ["--storage", "image", "--workers", "0", "--instruction-state", "--text-encoder", tiny_bert]
    assert main(["convert", str(source), "--repo-id", "test/instruction_state", "--root", str(root), *flags]) == 0
    dataset = load(root)
    assert tuple(dataset.meta.features[OBS_ENV_STATE]["shape"]) == (TINY_BERT_DIM,)
    encoder = FrozenTextEncoder(tiny_bert)
    tasks = set()
    for index in range(len(dataset)):
        item = dataset[index]
        tasks.add(item["task"])
        np.testing.assert_array_equal(item[OBS_ENV_STATE].numpy(), encoder.encode([item["task"]])[0].numpy())
    assert tasks == {"push the red moon to the blue cube", "slide the green star left"}


def test_a_text_encoder_that_does_not_load_fails_before_anything_starts(tmp_path, capsys):
    missing = str(tmp_path / "no_encoder")
    with pytest.raises(ValueError, match=f"--env.text_encoder='{missing}'"):
        env_config(missing)
    root = tmp_path / "out"
    flags = ["--repo-id", "t/x", "--root", str(root), "--instruction-state", "--text-encoder", missing]
    assert main(["collect", *flags, "--episodes", "1", "--workers", "0"]) == 1
    assert f"--text-encoder='{missing}'" in capsys.readouterr().err
    assert not root.exists() and not any(tmp_path.iterdir())  # nothing written, no work folder either
    assert main(["collect", "--repo-id", "t/x", "--root", str(root), "--text-encoder", missing]) == 1
    assert "pass that flag too" in capsys.readouterr().err


def save_act(folder, env_state_dim: int | None):
    return save_tiny_act(folder, H, W, env_state_dim, chunk=2)


def lerobot_eval(commands, checkpoint, output_dir, text_encoder, envs: int):
    return commands.run(
        [
            "lerobot-eval",
            f"--policy.path={checkpoint}",
            "--policy.device=cpu",
            "--env.type=language_table",
            f"--env.observation_height={H}",
            f"--env.observation_width={W}",
            "--env.episode_length=3",
            "--env.instruction_state=true",
            f"--env.text_encoder={text_encoder}",
            f"--eval.n_episodes={envs}",
            f"--eval.batch_size={envs}",
            "--eval.use_async_envs=false",  # the worker processes: tested above, on their own
            f"--output_dir={output_dir}",
        ]
    )


def test_lerobot_eval_runs_an_act_that_reads_the_instruction_state(tmp_path, commands, tiny_bert):
    checkpoint = save_act(tmp_path / "act", TINY_BERT_DIM)
    result = lerobot_eval(commands, checkpoint, tmp_path / "eval", tiny_bert, 2)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-5000:]
    assert json.loads((tmp_path / "eval" / "eval_info.json").read_text())["overall"]["n_episodes"] == 2


def test_lerobot_eval_refuses_an_environment_state_of_another_length(tmp_path, commands, tiny_bert):
    checkpoint = save_act(tmp_path / "act", TINY_BERT_DIM + 4)
    result = lerobot_eval(commands, checkpoint, tmp_path / "eval", tiny_bert, 1)
    assert result.returncode != 0
    message = f"trained on {OBS_ENV_STATE} of length {TINY_BERT_DIM + 4}, but --env.text_encoder='{tiny_bert}' "
    assert message + f"gives length {TINY_BERT_DIM}" in result.stderr
    assert not (tmp_path / "eval" / "eval_info.json").exists()


def test_a_policy_that_reads_the_instruction_state_needs_the_env_to_give_it(tiny_bert):
    wanted = {OBS_ENV_STATE: PolicyFeature(type=FeatureType.ENV, shape=(TINY_BERT_DIM,))}
    with pytest.raises(ValueError, match=f"length {TINY_BERT_DIM}; pass --env.instruction_state=true"):
        LanguageTableEnvConfig().check_policy_inputs(wanted)
    env_config(tiny_bert).check_policy_inputs(wanted)  # the right length passes
    LanguageTableEnvConfig().check_policy_inputs({})  # a policy without it needs nothing


def test_the_latency_probe_gives_an_act_the_instruction_state_it_reads(tmp_path, tiny_bert):
    """`slotwm-quality latency` times a policy in the env lerobot-eval would give it: with the instruction's
    embedding for an ACT trained on it, without for one that never saw it."""
    from lerobot.configs.policies import PreTrainedConfig

    from lerobot_slotwm.quality.latency import env_config_for

    reading = PreTrainedConfig.from_pretrained(save_act(tmp_path / "reading", TINY_BERT_DIM))
    blind = PreTrainedConfig.from_pretrained(save_act(tmp_path / "blind", None))
    env = env_config_for(reading, text_encoder=tiny_bert)
    assert env.instruction_state and env.features[ENV_STATE_KEY].shape == (TINY_BERT_DIM,)
    assert not env_config_for(blind).instruction_state and not env_config_for(blind).object_locations
