"""The whole pipeline through the commands a user types, on the route of a user with Google's recordings: RLDS
shards -> convert -> background (the empty scene from the frames) -> lerobot-train (savi, twice) -> extract-slots ->
lerobot-train (world_model) -> imagine -> lerobot-train (action_decoder) -> lerobot-eval on our simulator, whose env
gives the policy nothing but the frame, the robot state and the instruction. Tiny sizes, a few steps each: this
checks that the pieces fit together, not that the policy is good (that is a benchmark). The shards hold our
simulator's frames at Google's aspect ratio (convert resizes them), so that the background estimate sees a board."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from rlds_fixture import FixtureEpisode, write_rlds_dataset

from lerobot_slotwm.pipeline.commands import CPU_CONFIGS

SIZE = 32
IMAGE = "observation.images.rgb"
# configs/cpu/ conditions 5 slots on the 4 blocks and the pusher: one more for the rest of the scene.
NUM_SLOTS = 6
BIN = Path(sys.executable).parent
TINY_SAVI = [
    f"--policy.savi.image_size={SIZE}", f"--policy.savi.num_slots={NUM_SLOTS}", "--policy.savi.slot_dim=16",
    "--policy.savi.encoder_channels=8", "--policy.savi.encoder_mlp_dim=16", "--policy.savi.slot_mlp_dim=32",
    "--policy.savi.init_mlp_dim=32", "--policy.savi.predictor_num_heads=2", "--policy.savi.predictor_ff_dim=32",
    "--policy.savi.predictor_lstm_dim=16", "--policy.savi.decoder_channels=8", "--policy.savi.clip_len=3",
]  # fmt: skip
TINY_WORLD_MODEL = [
    "--policy.world_model.history=3", "--policy.world_model.rollout=2", "--policy.world_model.d_model=16",
    "--policy.world_model.num_layers=1", "--policy.world_model.num_heads=2", "--policy.world_model.ff_dim=32",
]  # fmt: skip
TINY_DECODER = ["--policy.action_decoder.num_future=2", "--policy.action_decoder.num_layers=1",
                "--policy.action_decoder.num_heads=2", "--policy.action_decoder.ff_dim=16"]  # fmt: skip


def run(commands, command: list[str]) -> str:
    result = commands.run(command)
    assert result.returncode == 0, f"{command[0]} failed:\n{result.stdout[-3000:]}\n{result.stderr[-6000:]}"
    return result.stdout + result.stderr


def train(commands, stage: str, dataset_root: Path, output_dir: Path, *extra: str) -> Path:
    """lerobot-train on the stage's configs/cpu/ JSON, shrunk to tiny sizes and two steps."""
    run(commands, [
        str(BIN / "lerobot-train"), f"--config_path={CPU_CONFIGS / f'{stage}.json'}",
        f"--dataset.repo_id=local/{dataset_root.name}", f"--dataset.root={dataset_root}",
        f"--output_dir={output_dir}", "--steps=2", "--batch_size=2", "--num_workers=0", "--save_freq=2",
        "--log_freq=1", "--wandb.enable=false", *TINY_SAVI, *extra,
    ])  # fmt: skip
    checkpoint = output_dir / "checkpoints" / "last" / "pretrained_model"
    assert (checkpoint / "model.safetensors").is_file()
    return checkpoint


def simulator_episodes(count: int, steps: int, height: int, width: int) -> list[FixtureEpisode]:
    """Episodes of our simulator under random actions, stored as Google's recordings store theirs."""
    from lerobot_slotwm.sim.env import LanguageTableEnv

    env = LanguageTableEnv(task="block2block", blocks="4", render_height=height, render_width=width)
    rng = np.random.default_rng(0)
    episodes = []
    try:
        for seed in range(count):
            observation, info = env.reset(seed=seed)
            images, actions, effector, target = [], [], [], []
            for _ in range(steps):
                action = rng.uniform(-0.03, 0.03, 2).astype(np.float32)
                images.append(observation["rgb"])
                effector.append(observation["effector_translation"])
                target.append(observation["effector_target_translation"])
                actions.append(action)
                observation, *_ = env.step(action)
            episodes.append(FixtureEpisode(
                np.stack(images), np.stack(actions), np.stack(effector), np.stack(target),
                env.task_description.encode("utf-8"),
            ))  # fmt: skip
    finally:
        env.close()
    return episodes


@pytest.fixture(scope="module")
def converted_demos(tmp_path_factory, commands) -> Path:
    """Google's route: RLDS shards -> `slotwm-data convert` at SAVi's size (the whole frame resized, not cropped)."""
    folder = tmp_path_factory.mktemp("data")
    shards = write_rlds_dataset(folder / "tfds", {"train": simulator_episodes(10, 11, 36, 64)}, num_shards=2)
    root = folder / "demos"
    run(commands, [
        str(BIN / "slotwm-data"), "convert", str(shards), "--image-size", str(SIZE), str(SIZE), "--storage=image",
        "--repo-id=local/demos", f"--root={root}",
    ])  # fmt: skip
    return root


def test_three_stages_train_with_lerobot_train_and_the_result_runs_in_lerobot_eval(
    converted_demos, tmp_path, tiny_t5, commands
):
    # configs/cpu/'s static slot draws the empty scene, estimated from the frames; its SAVi finds the blocks against
    # it. The first SAVi reads it, the later stages take it from there.
    empty_scene = tmp_path / "background.png"
    run(commands, [str(BIN / "slotwm-data"), "background", "--dataset-repo-id=local/demos",
                   f"--dataset-root={converted_demos}", f"--out={empty_scene}"])  # fmt: skip
    first_savi = train(commands, "savi", converted_demos, tmp_path / "savi", f"--policy.background_image={empty_scene}")
    assert json.loads((first_savi / "config.json").read_text())["savi"]["first_slots_from_pixels"]
    # Fine-tuned on longer clips; the later stages' configs keep saying the first clip length, and need not.
    savi = train(
        commands, "savi_long_clips", converted_demos, tmp_path / "savi_long", f"--policy.init_from={first_savi}",
        "--policy.savi.clip_len=4",
    )  # fmt: skip

    slots_root = tmp_path / "slots"
    run(commands, [str(BIN / "slotwm-data"), "extract-slots", f"--savi={savi}", "--dataset-repo-id=local/demos",
         f"--dataset-root={converted_demos}", "--repo-id=local/slots", f"--root={slots_root}"])  # fmt: skip
    assert_another_scene_is_refused(commands, savi, tmp_path / "other_scene")
    slots = LeRobotDataset("local/slots", root=slots_root)
    demos = LeRobotDataset("local/demos", root=converted_demos)
    assert slots.meta.total_frames == demos.meta.total_frames
    assert "observation.images.rgb" not in slots.meta.features
    assert tuple(slots[0]["observation.slots"].shape) == (NUM_SLOTS, 16)
    assert slots[0]["task"] == demos[0]["task"]

    text = f"--policy.text_encoder={tiny_t5}"
    world_model = train(
        commands, "world_model", slots_root, tmp_path / "wm", text, f"--policy.init_from={savi}", *TINY_WORLD_MODEL
    )
    # The world model's rollouts stored once per frame; the decoder trains on them, streamed as configs/cpu/ asks
    # (LeRobot 0.6.1 streams from --num_workers shards: with 0 it yields nothing).
    imagined_root = tmp_path / "imagined"
    run(commands, [str(BIN / "slotwm-data"), "imagine", f"--world-model={world_model}", "--dataset-repo-id=local/slots",
         f"--dataset-root={slots_root}", "--repo-id=local/imagined", f"--root={imagined_root}",
         f"--text-encoder={tiny_t5}"])  # fmt: skip
    assert_imagined_is_the_world_models_rollout(world_model, slots, imagined_root)
    policy = train(
        commands, "action_decoder", imagined_root, tmp_path / "ad", text, f"--policy.init_from={world_model}",
        "--num_workers=1", *TINY_WORLD_MODEL, *TINY_DECODER,
    )  # fmt: skip
    # The config's decoder (the recipe's) and the flags on top of it merge field by field.
    decoder = json.loads((policy / "config.json").read_text())["action_decoder"]
    assert (decoder["instruction_queries"], decoder["slot_identity"], decoder["num_future"]) == (2, True, 2)

    eval_dir = tmp_path / "eval"
    run(commands, [
        str(BIN / "lerobot-eval"), f"--policy.path={policy}", "--policy.device=cpu", "--env.type=language_table",
        f"--env.observation_height={SIZE}", f"--env.observation_width={SIZE}", "--env.episode_length=3",
        "--eval.n_episodes=2", "--eval.batch_size=2", "--eval.use_async_envs=false", f"--output_dir={eval_dir}",
    ])  # fmt: skip
    info = json.loads((eval_dir / "eval_info.json").read_text())
    assert info["overall"]["n_episodes"] == 2


def assert_another_scene_is_refused(commands, savi: Path, root: Path):
    """extract-slots refuses a dataset whose frames do not show the empty scene the SAVi draws (another camera)."""
    image = {"dtype": "image", "shape": (SIZE, SIZE, 3), "names": ["height", "width", "channels"]}
    other = LeRobotDataset.create("local/other", fps=10, root=root, use_videos=False, features={IMAGE: image})
    for _ in range(3):
        other.add_frame({IMAGE: np.full((SIZE, SIZE, 3), (0, 200, 0), np.uint8), "task": "push the red moon"})
    other.save_episode()
    other.finalize()
    out = root.parent / "other_slots"
    result = commands.run([
        str(BIN / "slotwm-data"), "extract-slots", f"--savi={savi}", "--dataset-repo-id=local/other",
        f"--dataset-root={root}", "--repo-id=local/other_slots", f"--root={out}",
    ])  # fmt: skip
    assert result.returncode == 1
    assert "draws at only 0 % of their pixels" in result.stderr and "another camera or scene" in result.stderr
    assert not out.exists()


def assert_imagined_is_the_world_models_rollout(checkpoint: Path, slots: LeRobotDataset, imagined_root: Path):
    """Every frame's stored rollout is the world model's from that frame's window (first frame repeated before the
    episode's start), and the other columns are the slots dataset's."""
    import torch

    from lerobot_slotwm.quality.checkpoints import load_world_model_from, read_stage_checkpoint

    config, state = read_stage_checkpoint(str(checkpoint))
    world_model, encoder = load_world_model_from(str(checkpoint), config, state, None, "cpu")
    imagined = LeRobotDataset("local/imagined", root=imagined_root)
    assert imagined.meta.total_frames == slots.meta.total_frames
    episode = slots.meta.episodes[1]
    start, end = episode["dataset_from_index"], episode["dataset_to_index"]
    for t in (start, start + 1, end - 1):
        window = torch.stack([slots[max(start, t + d)]["observation.slots"] for d in range(-2, 1)])  # history 3
        with torch.no_grad():
            live = world_model.rollout(window[None], encoder.encode([slots[t]["task"]]), 2)[0]
        frame = imagined[t]
        assert torch.allclose(frame["observation.imagined_slots"], live, atol=1e-5)
        assert torch.equal(frame["observation.slots"], slots[t]["observation.slots"])
        assert torch.equal(frame["action"], slots[t]["action"]) and frame["task"] == slots[t]["task"]


def test_imagine_refuses_a_dataset_without_slots_and_writes_nothing(converted_demos, tmp_path, tiny_t5):
    from tiny_models import tiny_slotwm_config

    from dataset_tools.imagine import imagine_dataset
    from dataset_tools.writer import OutputTarget
    from lerobot_slotwm.modeling_slotwm import SlotWMPolicy

    SlotWMPolicy(tiny_slotwm_config("savi", tiny_t5)).save_pretrained(tmp_path / "savi")
    world_model = SlotWMPolicy(tiny_slotwm_config("world_model", tiny_t5, init_from=tmp_path / "savi"))
    world_model.save_pretrained(tmp_path / "world_model")
    target = OutputTarget("local/imagined", tmp_path / "imagined")
    with pytest.raises(ValueError, match=r"has no 'observation.slots' feature.*slotwm-data extract-slots"):
        imagine_dataset(str(tmp_path / "world_model"), "local/demos", str(converted_demos), target)
    assert not target.root.exists()


def test_world_model_stage_on_an_image_dataset_fails_with_a_clear_message(converted_demos, tmp_path, tiny_t5, commands):
    result = commands.run(
        # The dataset is checked before the checkpoint is read: any folder will do as init_from.
        [str(BIN / "lerobot-train"), "--policy.type=slotwm", "--policy.stage=world_model", "--policy.device=cpu",
         f"--policy.init_from={tmp_path}",
         "--policy.push_to_hub=false", "--dataset.repo_id=local/demos", f"--dataset.root={converted_demos}",
         f"--output_dir={tmp_path / 'out'}", "--steps=1", "--num_workers=0", "--wandb.enable=false",
         f"--policy.text_encoder={tiny_t5}", *TINY_SAVI],
    )  # fmt: skip
    assert result.returncode != 0
    assert "extract-slots" in result.stderr


def test_episodes_encoded_together_get_the_slots_each_gets_alone_in_their_order():
    import torch
    from tiny_models import SIZE as TINY_SIZE
    from tiny_models import tiny_savi

    from dataset_tools.extract_slots import _encode_episodes
    from lerobot_slotwm.nn.savi import SAVi

    torch.manual_seed(0)
    savi = SAVi(tiny_savi()).eval()
    frames = torch.rand(10, 3, TINY_SIZE, TINY_SIZE)
    episodes = [list(frames[:2]), list(frames[2:7]), list(frames[7:])]  # 2, 5 and 3 frames, not longest first
    encoded = _encode_episodes(savi, episodes, None, "cpu", torch)
    with torch.no_grad():
        alone = [savi.encode(torch.stack(episode)[None] * 2 - 1)[0].numpy() for episode in episodes]
    assert [e.shape[0] for e in encoded] == [2, 5, 3]
    for together, by_itself in zip(encoded, alone, strict=True):
        assert np.allclose(together, by_itself, atol=1e-6)


def test_extract_slots_refuses_frames_of_another_size_than_the_savi_and_writes_nothing(converted_demos, tmp_path):
    from lerobot.configs import FeatureType, PolicyFeature

    from dataset_tools.extract_slots import extract_slots
    from dataset_tools.writer import OutputTarget
    from lerobot_slotwm.configuration_slotwm import SlotWMConfig
    from lerobot_slotwm.modeling_slotwm import SlotWMPolicy
    from lerobot_slotwm.nn.savi import SAViConfig

    image = PolicyFeature(type=FeatureType.VISUAL, shape=(3, 16, 16))
    config = SlotWMConfig(device="cpu", savi=SAViConfig(image_size=16, num_slots=2, slot_dim=16, predictor_num_heads=2),
                          input_features={"observation.images.rgb": image}, push_to_hub=False)  # fmt: skip
    SlotWMPolicy(config).save_pretrained(tmp_path / "savi16")
    target = OutputTarget("local/slots", tmp_path / "slots")
    with pytest.raises(ValueError, match=r"is 32x32, but the SAVi .* was trained on 16x16 frames.*--image-size 16 16"):
        extract_slots(str(tmp_path / "savi16"), "local/demos", str(converted_demos), target)
    assert not target.root.exists()
