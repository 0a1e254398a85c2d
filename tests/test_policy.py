"""The slotwm policy's three stages, checkpoints and inference on synthetic batches (tiny sizes, no dataset)."""

import dataclasses
from pathlib import Path

import draccus
import numpy as np
import pytest
import torch
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.configs.train import TrainPipelineConfig
from PIL import Image
from tiny_models import HISTORY, ROLLOUT, SIZE, SLOT_DIM, SLOTS, tiny_savi, tiny_slotwm_config

from lerobot_slotwm.configuration_slotwm import SlotWMConfig
from lerobot_slotwm.modeling_slotwm import SlotWMPolicy
from lerobot_slotwm.nn.lslotformer import slot_loss

INSTRUCTIONS = ["push the red moon to the blue cube", "slide the star next to the pentagon"]
CONFIG_FILES = sorted((Path(__file__).parents[1] / "configs").glob("*/*.json"))
make_config = tiny_slotwm_config


def savi_batch(batch_size=2):
    """Clips of a grey board with a coloured square moving one pixel per frame: something slots can reconstruct."""
    video = torch.full((batch_size, 3, 3, SIZE, SIZE), 0.2)
    for sample in range(batch_size):
        for frame in range(3):
            top, left = 3 + 2 * sample, 4 + frame
            video[sample, frame, :, top : top + 5, left : left + 5] = torch.tensor([1.0, 0.4, 0.4])[:, None, None]
    return {"observation.images.rgb": video, "task": INSTRUCTIONS[:batch_size]}


def with_object_locations(batch):
    """`savi_batch` plus the square's centre in every frame as the one block's (row, column) in [0, 1]."""
    batch_size = batch["observation.images.rgb"].shape[0]
    rows = torch.tensor([3 + 2 * sample + 2.5 for sample in range(batch_size)])[:, None].expand(-1, 3)
    columns = torch.tensor([4 + frame + 2.5 for frame in range(3)])[None].expand(batch_size, -1)
    positions = torch.stack([rows, columns], dim=-1)[:, :, None] / SIZE  # (B, clip, 1 block, 2)
    return {**batch, "observation.object_locations": positions}


def slots_batch(frames, batch_size=2):
    generator = torch.Generator().manual_seed(1)
    return {
        "observation.slots": torch.randn(batch_size, frames, SLOTS, SLOT_DIM, generator=generator),
        "action": torch.randn(batch_size, 1, 2, generator=generator),
        "task": INSTRUCTIONS[:batch_size],
    }


def overfit(policy, batch, steps=40, lr=3e-3):
    optimizer = torch.optim.Adam(policy.get_optim_params(), lr=lr)
    losses = []
    for _ in range(steps):
        policy.train()
        loss, _ = policy.forward(batch)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    return losses


@pytest.fixture(scope="module")
def stage_checkpoints(tmp_path_factory, tiny_t5):
    """Train each stage a few steps on a tiny batch and save it, each stage starting from the previous one."""
    torch.manual_seed(0)
    root = tmp_path_factory.mktemp("stages")
    losses = {}
    savi = SlotWMPolicy(make_config("savi", tiny_t5))
    losses["savi"] = overfit(savi, savi_batch())
    savi.save_pretrained(root / "savi")
    world_model = SlotWMPolicy(make_config("world_model", tiny_t5, init_from=root / "savi"))
    losses["world_model"] = overfit(world_model, slots_batch(HISTORY + ROLLOUT))
    world_model.save_pretrained(root / "world_model")
    decoder = SlotWMPolicy(make_config("action_decoder", tiny_t5, init_from=root / "world_model"))
    losses["action_decoder"] = overfit(decoder, slots_batch(HISTORY))
    decoder.save_pretrained(root / "action_decoder")
    return root, losses, {"savi": savi, "world_model": world_model, "action_decoder": decoder}


@pytest.mark.parametrize("stage", ["savi", "world_model", "action_decoder"])
def test_each_stage_loss_falls_on_a_tiny_batch(stage_checkpoints, stage):
    _, losses, _ = stage_checkpoints
    assert losses[stage][-1] < 0.7 * losses[stage][0], losses[stage]


def test_later_stages_start_from_the_previous_checkpoint_and_keep_it_frozen(stage_checkpoints):
    _, _, policies = stage_checkpoints
    savi, world_model, decoder = policies["savi"], policies["world_model"], policies["action_decoder"]
    for name, tensor in savi.savi.state_dict().items():
        assert torch.equal(world_model.savi.state_dict()[name], tensor), name
        assert torch.equal(decoder.savi.state_dict()[name], tensor), name
    for name, tensor in world_model.world_model.state_dict().items():
        assert torch.equal(decoder.world_model.state_dict()[name], tensor), name
    decoder.train()
    assert decoder.action_decoder.training and not decoder.savi.training and not decoder.world_model.training
    optimised = {id(p) for p in decoder.get_optim_params()}
    assert optimised == {id(p) for p in decoder.action_decoder.parameters()}
    assert not any(p.requires_grad for p in decoder.world_model.parameters())


def test_checkpoint_holds_no_text_encoder_weights(stage_checkpoints):
    from safetensors.torch import load_file

    root, _, _ = stage_checkpoints
    keys = load_file(root / "action_decoder" / "model.safetensors").keys()
    assert {key.split(".")[0] for key in keys} == {"savi", "world_model", "action_decoder"}


def test_saved_policy_acts_identically_after_loading_and_reset_clears_memory(stage_checkpoints):
    root, _, policies = stage_checkpoints
    original = policies["action_decoder"].eval()
    loaded = SlotWMPolicy.from_pretrained(root / "action_decoder")
    generator = torch.Generator().manual_seed(3)
    frames = [torch.rand(2, 3, SIZE, SIZE, generator=generator) for _ in range(4)]

    def act(policy):
        policy.reset()
        return torch.stack([policy.select_action({"observation.images.rgb": f, "task": INSTRUCTIONS}) for f in frames])

    actions = act(original)
    assert actions.shape == (4, 2, 2)
    assert torch.equal(actions, act(loaded))
    # Without reset the policy remembers the last frames, so the same first frame gives another action.
    remembered = loaded.select_action({"observation.images.rgb": frames[0], "task": INSTRUCTIONS})
    assert not torch.allclose(remembered, actions[0])
    loaded.reset()
    assert torch.equal(loaded.select_action({"observation.images.rgb": frames[0], "task": INSTRUCTIONS}), actions[0])


def test_the_instruction_changes_the_action(stage_checkpoints):
    _, _, policies = stage_checkpoints
    policy = policies["action_decoder"].eval()
    frame = torch.rand(1, 3, SIZE, SIZE, generator=torch.Generator().manual_seed(4))
    actions = []
    for instruction in INSTRUCTIONS:
        policy.reset()
        actions.append(policy.select_action({"observation.images.rgb": frame, "task": [instruction]}))
    assert not torch.allclose(actions[0], actions[1])


def imagined_batch(policy, batch, steps=ROLLOUT):
    """`batch` plus what `slotwm-data imagine` stores: the policy's world-model rollout from the window, repeated over
    the window's frames as LeRobot reads it (only the current frame's is used)."""
    with torch.no_grad():
        rollout = policy._imagine(batch["observation.slots"], batch["task"], steps)
    window = batch["observation.slots"].shape[1]
    return {**batch, "observation.imagined_slots": rollout[:, None].expand(-1, window, -1, -1, -1).clone()}


def fresh_decoder(stage_checkpoints, tiny_t5):
    root, _, _ = stage_checkpoints
    torch.manual_seed(5)
    return SlotWMPolicy(make_config("action_decoder", tiny_t5, init_from=root / "world_model"))


def test_action_decoder_trains_the_same_on_stored_world_model_rollouts(stage_checkpoints, tiny_t5):
    live, stored = fresh_decoder(stage_checkpoints, tiny_t5), fresh_decoder(stage_checkpoints, tiny_t5)
    batch = slots_batch(HISTORY)
    stored_batch = imagined_batch(stored, batch)
    calls = {"live": 0, "stored": 0}
    for name, policy in (("live", live), ("stored", stored)):  # count the world model's one-step predictions
        predict = policy.world_model._predict

        def counted(*args, name=name, predict=predict):
            calls[name] += 1
            return predict(*args)

        policy.world_model._predict = counted
    live_losses = overfit(live, batch, steps=5)
    stored_losses = overfit(stored, stored_batch, steps=5)
    assert stored_losses == pytest.approx(live_losses, rel=1e-5)
    assert live_losses[-1] < live_losses[0]
    # A live rollout every step; from the stored ones, only the first batch's check.
    assert calls == {"live": 5 * ROLLOUT, "stored": ROLLOUT}


def reading_tokens(config, text_tokens=True):
    config.world_model = dataclasses.replace(config.world_model, text_tokens=text_tokens)
    return config


@pytest.fixture(scope="module")
def token_checkpoints(stage_checkpoints, tiny_t5, tmp_path_factory):
    """The world model and action decoder stages again from the same SAVi, the world model attending over the
    instruction's token states."""
    root, _, _ = stage_checkpoints
    out = tmp_path_factory.mktemp("token_stages")
    torch.manual_seed(0)
    world_model = SlotWMPolicy(reading_tokens(make_config("world_model", tiny_t5, init_from=root / "savi")))
    losses = {"world_model": overfit(world_model, slots_batch(HISTORY + ROLLOUT))}
    world_model.save_pretrained(out / "world_model")
    decoder = SlotWMPolicy(reading_tokens(make_config("action_decoder", tiny_t5, init_from=out / "world_model")))
    losses["action_decoder"] = overfit(decoder, slots_batch(HISTORY))
    decoder.save_pretrained(out / "action_decoder")
    return out, losses, {"world_model": world_model, "action_decoder": decoder}


@pytest.mark.parametrize("stage", ["world_model", "action_decoder"])
def test_stages_reading_token_states_train_on_them(token_checkpoints, stage):
    _, losses, policies = token_checkpoints
    assert losses[stage][-1] < 0.5 * losses[stage][0], losses[stage]
    policy = policies[stage].eval()
    batch = slots_batch(HISTORY + ROLLOUT if stage == "world_model" else HISTORY)
    history = batch["observation.slots"][:, :HISTORY]
    states, padding = policy.text_encoder.encode_tokens(batch["task"])
    assert padding.any() and states.shape[1] > 1  # two instructions of different lengths
    with torch.no_grad():
        by_hand = policy.world_model.rollout(history, states, ROLLOUT, padding)
        assert torch.equal(policy._imagine(history, batch["task"], ROLLOUT), by_hand)
        if stage == "world_model":
            future = batch["observation.slots"][:, HISTORY:]
            assert policy.forward(batch)[0].item() == pytest.approx(slot_loss(by_hand, future).mean().item())


def test_a_policy_reading_token_states_acts_the_same_after_loading(token_checkpoints):
    root, _, policies = token_checkpoints
    loaded = SlotWMPolicy.from_pretrained(root / "action_decoder")
    assert loaded.world_model.config.text_tokens
    frames = [torch.rand(2, 3, SIZE, SIZE, generator=torch.Generator().manual_seed(seed)) for seed in range(3)]
    actions = {}
    for name, policy in (("trained", policies["action_decoder"].eval()), ("loaded", loaded)):
        policy.reset()
        actions[name] = torch.stack(
            [policy.select_action({"observation.images.rgb": f, "task": INSTRUCTIONS}) for f in frames]
        )
    assert actions["trained"].shape == (3, 2, 2) and torch.equal(actions["trained"], actions["loaded"])
    loaded.reset()
    other = loaded.select_action({"observation.images.rgb": frames[0], "task": INSTRUCTIONS[::-1]})
    assert not torch.allclose(other, actions["loaded"][0])


def test_imagine_stores_the_rollouts_a_decoder_reading_token_states_sees(token_checkpoints, tiny_t5):
    from dataset_tools.imagine import _imagine_episode

    root, _, _ = token_checkpoints
    policy = SlotWMPolicy(reading_tokens(make_config("action_decoder", tiny_t5, init_from=root / "world_model")))
    batch = slots_batch(HISTORY, batch_size=1)
    stored = _imagine_episode(
        policy.world_model, policy.text_encoder, batch["observation.slots"][0], batch["task"][0], HISTORY, ROLLOUT, 2,
        from_current=False,
    )  # fmt: skip
    stored_last = torch.from_numpy(stored[-1])[None, None].expand(-1, HISTORY, -1, -1, -1)
    with torch.no_grad():
        live = policy.forward(batch)[0].item()
        assert policy.forward({**batch, "observation.imagined_slots": stored_last})[0].item() == pytest.approx(live)


@pytest.mark.parametrize("trained_on_tokens", [False, True])
def test_a_world_model_is_refused_by_a_config_that_reads_the_instruction_the_other_way(
    stage_checkpoints, token_checkpoints, tiny_t5, trained_on_tokens
):
    root = (token_checkpoints if trained_on_tokens else stage_checkpoints)[0]
    config = reading_tokens(
        make_config("action_decoder", tiny_t5, init_from=root / "world_model"), not trained_on_tokens
    )
    with pytest.raises(
        ValueError,
        match=rf"--policy.world_model.text_tokens={trained_on_tokens} \(checkpoint\) vs {not trained_on_tokens}",
    ):
        SlotWMPolicy(config)
    saved = SlotWMConfig.from_pretrained(root / "action_decoder")
    with pytest.raises(
        ValueError,
        match=rf"text_tokens={trained_on_tokens} \(checkpoint\), this config has "
        rf"--policy.world_model.text_tokens={not trained_on_tokens} \(here\)",
    ):
        SlotWMPolicy.from_pretrained(root / "action_decoder", config=reading_tokens(saved, not trained_on_tokens))


def test_stored_rollouts_of_another_world_model_are_refused(stage_checkpoints, tiny_t5):
    policy = fresh_decoder(stage_checkpoints, tiny_t5)
    batch = imagined_batch(policy, slots_batch(HISTORY))
    batch["observation.imagined_slots"] = batch["observation.imagined_slots"] + 0.01
    with pytest.raises(ValueError, match=r"not this world model's rollout.*slotwm-data imagine --world-model"):
        policy.forward(batch)


def from_current_decoder(stage_checkpoints, tiny_t5):
    """`fresh_decoder`'s weights, with the world model rolling out from the current frame alone."""
    root, _, _ = stage_checkpoints
    config = make_config("action_decoder", tiny_t5, init_from=root / "world_model")
    config.action_decoder = dataclasses.replace(config.action_decoder, rollout_from_current=True)
    torch.manual_seed(5)
    return SlotWMPolicy(config)


def test_a_decoder_rolling_out_from_the_current_frame_ignores_the_past_and_trains_on_imagine_from_current(
    stage_checkpoints, tiny_t5
):
    from dataset_tools.imagine import _imagine_episode

    policy, window = from_current_decoder(stage_checkpoints, tiny_t5), fresh_decoder(stage_checkpoints, tiny_t5)
    batch = slots_batch(HISTORY, batch_size=1)
    other_past = {**batch, "observation.slots": batch["observation.slots"].clone()}
    other_past["observation.slots"][:, :-1] += 1.0
    with torch.no_grad():
        assert torch.equal(policy.forward(batch)[0], policy.forward(other_past)[0])
        assert not torch.equal(window.forward(batch)[0], window.forward(other_past)[0])
        live_loss = policy.forward(batch)[0].item()
    # `slotwm-data imagine --from-current` on an episode of HISTORY frames: its last frame's rollout is this decoder's.
    episode = batch["observation.slots"][0]
    stored = _imagine_episode(
        policy.world_model, policy.text_encoder, episode, batch["task"][0], HISTORY, ROLLOUT, 4, from_current=True
    )
    stored_last = torch.from_numpy(stored[-1])[None, None].expand(-1, HISTORY, -1, -1, -1)
    with torch.no_grad():
        stored_loss = policy.forward({**batch, "observation.imagined_slots": stored_last})[0].item()
    assert stored_loss == pytest.approx(live_loss, rel=1e-5)
    # The window's rollouts (plain `imagine`) are refused, and the message names the flag.
    with pytest.raises(ValueError, match=r"imagine --world-model \S+ --from-current"):
        from_current_decoder(stage_checkpoints, tiny_t5).forward(imagined_batch(window, batch))


def test_stored_rollouts_shorter_than_num_future_name_the_flag(stage_checkpoints, tiny_t5):
    policy = fresh_decoder(stage_checkpoints, tiny_t5)
    batch = imagined_batch(policy, slots_batch(HISTORY), steps=ROLLOUT - 1)
    with pytest.raises(ValueError, match=rf"holds {ROLLOUT - 1} imagined steps.*num_future={ROLLOUT}"):
        policy.forward(batch)


def test_stored_rollouts_are_not_a_policy_input(tiny_t5):
    imagined = PolicyFeature(type=FeatureType.STATE, shape=(ROLLOUT, SLOTS, SLOT_DIM))
    slots = PolicyFeature(type=FeatureType.STATE, shape=(SLOTS, SLOT_DIM))
    features = {"observation.slots": slots, "observation.imagined_slots": imagined}
    config = make_config("action_decoder", tiny_t5, features=features)
    config.validate_features()
    assert "observation.imagined_slots" not in config.input_features
    assert "observation.slots" in config.input_features


def test_init_from_a_checkpoint_of_the_wrong_stage_is_refused(stage_checkpoints, tiny_t5):
    root, _, _ = stage_checkpoints
    with pytest.raises(ValueError, match="stage 'savi' checkpoint.*needs the checkpoint of stage 'world_model'"):
        SlotWMPolicy(make_config("action_decoder", tiny_t5, init_from=root / "savi"))
    with pytest.raises(ValueError, match="--policy.init_from"):
        SlotWMPolicy(make_config("world_model", tiny_t5))


def test_init_from_a_checkpoint_with_other_slot_sizes_is_refused(stage_checkpoints, tiny_t5):
    root, _, _ = stage_checkpoints
    features = {"observation.slots": PolicyFeature(type=FeatureType.STATE, shape=(4, SLOT_DIM))}
    config = make_config(
        "world_model", tiny_t5, init_from=root / "savi", savi=tiny_savi(num_slots=4), features=features
    )
    with pytest.raises(ValueError, match=r"--policy.savi.num_slots=3 \(checkpoint\) vs 4"):
        SlotWMPolicy(config)


def test_a_later_stage_without_init_from_says_so_before_checking_the_datasets_slots(tiny_t5):
    """Slots of another SAVi than the default one are the rule, so their size is no clue: init_from is."""
    features = {"observation.slots": PolicyFeature(type=FeatureType.STATE, shape=(4, SLOT_DIM))}
    with pytest.raises(ValueError, match=r"--policy.stage=world_model starts from a trained savi.*--policy.init_from="):
        SlotWMPolicy(make_config("world_model", tiny_t5, features=features))


def test_a_checkpoint_trained_on_another_image_size_is_refused_naming_both(stage_checkpoints, tiny_t5):
    root, _, _ = stage_checkpoints
    image = {"observation.images.rgb": PolicyFeature(type=FeatureType.VISUAL, shape=(3, 2 * SIZE, 2 * SIZE))}
    config = make_config("savi", tiny_t5, init_from=root / "savi", savi=tiny_savi(image_size=2 * SIZE), features=image)
    with pytest.raises(ValueError, match=rf"--policy.savi.image_size={SIZE} \(checkpoint\) vs {2 * SIZE} \(here\)"):
        SlotWMPolicy(config)


@pytest.mark.parametrize("path", CONFIG_FILES, ids=lambda path: f"{path.parent.name}/{path.name}")
def test_every_config_file_parses_as_lerobot_train_reads_it(path):
    """A field the code no longer has, left in a config file, would stop lerobot-train before its first step."""
    config = draccus.parse(TrainPipelineConfig, config_path=str(path), args=[])
    assert config.policy.type == "slotwm" and path.stem.startswith(config.policy.stage)
    config.policy.validate()


def test_later_stages_take_savis_training_only_fields_from_the_checkpoint(stage_checkpoints, tiny_t5):
    """A SAVi fine-tuned on longer clips feeds stages whose configs still say the first clip length."""
    root, _, _ = stage_checkpoints
    savi = tiny_savi(clip_len=7, saturation_loss_weight=2.0)
    config = SlotWMPolicy(make_config("world_model", tiny_t5, init_from=root / "savi", savi=savi)).config
    assert (config.savi.clip_len, config.savi.saturation_loss_weight) == (3, 0.0)


def test_savi_stage_fine_tunes_a_savi_checkpoint_on_other_clips(stage_checkpoints, tiny_t5):
    root, _, policies = stage_checkpoints
    config = make_config("savi", tiny_t5, init_from=root / "savi", savi=tiny_savi(clip_len=7, tracking_width=0.2))
    fine_tuned = SlotWMPolicy(config)
    assert (fine_tuned.config.savi.clip_len, fine_tuned.config.savi.tracking_width) == (7, 0.2)
    for name, tensor in policies["savi"].savi.state_dict().items():
        assert torch.equal(fine_tuned.savi.state_dict()[name], tensor), name
    with pytest.raises(ValueError, match=r"--policy.savi.slot_mlp_dim=32 \(checkpoint\) vs 8"):
        SlotWMPolicy(make_config("savi", tiny_t5, init_from=root / "savi", savi=tiny_savi(slot_mlp_dim=8)))


def test_world_model_stage_on_a_dataset_without_slots_says_how_to_make_one(tiny_t5):
    image = {"observation.images.rgb": PolicyFeature(type=FeatureType.VISUAL, shape=(3, SIZE, SIZE))}
    with pytest.raises(ValueError, match="extract-slots"):
        make_config("world_model", tiny_t5, features=image).validate_features()


def test_savi_stage_on_images_of_another_size_says_what_was_expected(tiny_t5):
    image = {"observation.images.rgb": PolicyFeature(type=FeatureType.VISUAL, shape=(3, 32, 32))}
    with pytest.raises(ValueError, match=r"16x16 frames.*--image-size 16 16"):
        make_config("savi", tiny_t5, features=image).validate_features()


def test_acting_on_frames_of_another_size_names_the_env_flags(stage_checkpoints):
    _, _, policies = stage_checkpoints
    policy = policies["action_decoder"]
    policy.reset()
    with pytest.raises(ValueError, match="--env.observation_height=16"):
        policy.select_action({"observation.images.rgb": torch.rand(1, 3, 24, 24), "task": INSTRUCTIONS[:1]})


@pytest.fixture(scope="module")
def conditioned_policies(tmp_path_factory, tiny_t5):
    """A SAVi conditioned on one block's position, trained a few steps with the position loss, and the later stages
    built on it (untrained: enough to act)."""
    torch.manual_seed(0)
    root = tmp_path_factory.mktemp("conditioned")
    savi_config = tiny_savi(num_conditioned_slots=1, position_loss_weight=1.0)
    savi = SlotWMPolicy(make_config("savi", tiny_t5, savi=savi_config))
    losses = overfit(savi, with_object_locations(savi_batch()), steps=30)
    savi.save_pretrained(root / "savi")
    world_model = SlotWMPolicy(make_config("world_model", tiny_t5, init_from=root / "savi", savi=savi_config))
    world_model.save_pretrained(root / "world_model")
    decoder = SlotWMPolicy(make_config("action_decoder", tiny_t5, init_from=root / "world_model", savi=savi_config))
    return losses, savi, decoder.eval()


def test_conditioned_savi_stage_trains_on_clips_with_object_locations(conditioned_policies):
    losses, savi, _ = conditioned_policies
    assert losses[-1] < 0.7 * losses[0], losses
    _, logs = savi.forward(with_object_locations(savi_batch()))
    assert set(logs) == {"recon_loss", "position_loss"}


def test_conditioned_savi_on_a_dataset_without_object_locations_names_the_flag(tiny_t5):
    image = {"observation.images.rgb": PolicyFeature(type=FeatureType.VISUAL, shape=(3, SIZE, SIZE))}
    savi = tiny_savi(num_conditioned_slots=1)
    with pytest.raises(ValueError, match=r"no 'observation.object_locations'.*--policy.savi.num_conditioned_slots=0"):
        make_config("savi", tiny_t5, savi=savi, features=image).validate_features()
    two_blocks = {**image, "observation.object_locations": PolicyFeature(type=FeatureType.STATE, shape=(2, 2))}
    with pytest.raises(ValueError, match=r"\(2, 2\).*--policy.savi.num_conditioned_slots=1: set it to the number"):
        make_config("savi", tiny_t5, savi=savi, features=two_blocks).validate_features()


def test_conditioned_policy_starts_from_the_first_frames_object_locations(conditioned_policies):
    _, _, policy = conditioned_policies
    generator = torch.Generator().manual_seed(5)
    frames = [torch.rand(1, 3, SIZE, SIZE, generator=generator) for _ in range(2)]
    here, there = torch.tensor([[[0.3, 0.4]]]), torch.tensor([[[0.7, 0.6]]])

    def act(first_positions, later_positions):
        policy.reset()
        return [
            policy.select_action(
                {"observation.images.rgb": frame, "observation.object_locations": positions, "task": INSTRUCTIONS[:1]}
            )  # fmt: skip
            for frame, positions in zip(frames, (first_positions, later_positions), strict=True)
        ]

    first, second = act(here, here)
    assert not torch.allclose(act(there, here)[0], first)
    assert torch.equal(act(here, there)[1], second)  # later frames' positions are not read
    policy.reset()
    with pytest.raises(ValueError, match=r"no 'observation.object_locations'.*--env.type=language_table"):
        policy.select_action({"observation.images.rgb": frames[0], "task": INSTRUCTIONS[:1]})


def test_a_policy_whose_savi_finds_the_objects_in_the_pixels_reads_no_simulator_state(tmp_path, tiny_t5):
    """Trained on a dataset that records the objects' positions, it declares no such input (so lerobot-eval asks no
    env for them), its stages pass the option on, and it acts on frames and the instruction alone."""
    savi_config = tiny_savi(num_conditioned_slots=SLOTS - 1, static_learned_slots=True, static_slot_background=True,
                            position_tracking=True, first_slots_from_pixels=True)  # fmt: skip
    Image.fromarray(np.full((SIZE, SIZE, 3), 51, dtype=np.uint8)).save(tmp_path / "empty.png")  # savi_batch's board
    config = dataclasses.replace(
        make_config("savi", tiny_t5, savi=savi_config), background_image=str(tmp_path / "empty.png")
    )
    assert "observation.object_locations" in config.input_features  # what the dataset holds
    savi = SlotWMPolicy(config)
    assert "observation.object_locations" not in savi.config.input_features
    loss, logs = savi.forward(savi_batch())  # no positions in the batch
    assert torch.isfinite(loss) and set(logs) == {"recon_loss"}
    savi.save_pretrained(tmp_path / "savi")
    later = dataclasses.replace(savi_config, first_slots_from_pixels=False)  # a later stage's config need not say it
    world_model = SlotWMPolicy(make_config("world_model", tiny_t5, init_from=tmp_path / "savi", savi=later))
    assert world_model.config.savi.first_slots_from_pixels
    world_model.save_pretrained(tmp_path / "world_model")
    decoder = SlotWMPolicy(make_config("action_decoder", tiny_t5, init_from=tmp_path / "world_model", savi=later))
    assert "observation.object_locations" not in decoder.config.input_features
    decoder.eval().reset()
    frame = savi_batch(1)["observation.images.rgb"][:, 0]
    action = decoder.select_action({"observation.images.rgb": frame, "task": INSTRUCTIONS[:1]})
    assert action.shape == (1, 2) and torch.isfinite(action).all()


def test_a_world_model_trained_on_static_histories_trains_and_its_decoder_stage_says_so(stage_checkpoints, tmp_path):
    root, _, _ = stage_checkpoints
    tiny_t5 = SlotWMPolicy.from_pretrained(root / "world_model").config.text_encoder
    config = make_config("world_model", tiny_t5, init_from=root / "savi")
    config.world_model.static_history_fraction = 1.0
    world_model = SlotWMPolicy(config)
    batch = slots_batch(HISTORY + ROLLOUT)
    still = {**batch, "observation.slots": batch["observation.slots"].clone()}
    still["observation.slots"][:, : HISTORY - 1] = torch.randn(
        2, HISTORY - 1, SLOTS, SLOT_DIM
    )  # only the newest counts
    assert torch.equal(world_model.forward(batch)[0], world_model.forward(still)[0])
    world_model.save_pretrained(tmp_path / "world_model")
    decoder = SlotWMPolicy(make_config("action_decoder", tiny_t5, init_from=tmp_path / "world_model"))
    assert decoder.config.world_model.static_history_fraction == 1.0  # taken from the checkpoint, no mismatch


def test_a_static_slot_background_is_read_from_its_png_and_kept_by_the_checkpoints(tmp_path, tiny_t5):
    savi_config = tiny_savi(num_conditioned_slots=SLOTS - 1, static_learned_slots=True, static_slot_background=True)
    config = make_config("savi", tiny_t5, savi=savi_config)
    with pytest.raises(ValueError, match="pass --policy.background_image=<png>.*slotwm-data empty-scene"):
        SlotWMPolicy(config)
    with pytest.raises(FileNotFoundError, match="--policy.background_image=.*missing.png: no such file"):
        SlotWMPolicy(dataclasses.replace(config, background_image=str(tmp_path / "missing.png")))
    small = tmp_path / "small.png"
    Image.fromarray(np.zeros((8, 8, 3), dtype=np.uint8)).save(small)
    with pytest.raises(ValueError, match=rf"small.png is 8x8 px; SAVi draws {SIZE}x{SIZE}.*--image-size {SIZE} {SIZE}"):
        SlotWMPolicy(dataclasses.replace(config, background_image=str(small)))
    with pytest.raises(ValueError, match="--policy.background_image is the picture of.*static_slot_background=true"):
        SlotWMPolicy(dataclasses.replace(make_config("savi", tiny_t5), background_image=str(small)))

    pixels = np.random.default_rng(0).integers(0, 256, (SIZE, SIZE, 3), dtype=np.uint8)
    Image.fromarray(pixels).save(tmp_path / "empty.png")
    savi = SlotWMPolicy(dataclasses.replace(config, background_image=str(tmp_path / "empty.png")))
    expected = torch.from_numpy(pixels).permute(2, 0, 1).float() / 255 * 2 - 1
    assert torch.equal(savi.savi.background, expected)
    savi.save_pretrained(tmp_path / "savi")
    (tmp_path / "empty.png").unlink()  # the checkpoints need the png no more
    assert torch.equal(SlotWMPolicy.from_pretrained(tmp_path / "savi").savi.background, expected)
    world_model = SlotWMPolicy(make_config("world_model", tiny_t5, init_from=tmp_path / "savi", savi=savi_config))
    assert torch.equal(world_model.savi.background, expected)
    with pytest.raises(ValueError, match="keeps the picture it trained with; leave --policy.background_image out"):
        SlotWMPolicy(dataclasses.replace(config, init_from=str(tmp_path / "savi"), background_image=str(small)))


def test_stage_delta_indices():
    config = SlotWMConfig(device="cpu", stage="world_model")
    assert config.observation_delta_indices == list(range(-5, 11))
    assert config.action_delta_indices is None
    config = SlotWMConfig(device="cpu", stage="action_decoder")
    assert config.observation_delta_indices == list(range(-5, 1)) and config.action_delta_indices == [0]
    with pytest.raises(ValueError, match=r"--policy.stage='everything' is not a stage.*'savi'"):
        SlotWMConfig(device="cpu", stage="everything").validate()


class RecordingHub:
    """Stands in for the Hugging Face hub client (no machine here reaches the hub): `upload_folder` keeps what it
    receives under `store/<repo_id>/`, `hf_hub_download` serves it back."""

    def __init__(self, store):
        self.store = store
        self.uploads = []

    def api(self, *args, **kwargs):
        return self

    def create_repo(self, repo_id, **kwargs):
        return type("RepoUrl", (), {"repo_id": repo_id})()

    def upload_folder(self, repo_id, folder_path, allow_patterns=None, ignore_patterns=None, **kwargs):
        import fnmatch
        import shutil
        from pathlib import Path

        for path in Path(folder_path).rglob("*"):
            name = path.relative_to(folder_path).as_posix()
            allowed = allow_patterns is None or any(fnmatch.fnmatch(name, p) for p in allow_patterns)
            ignored = any(fnmatch.fnmatch(name, p) for p in ignore_patterns or [])
            if path.is_file() and allowed and not ignored:
                (self.store / repo_id / name).parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(path, self.store / repo_id / name)
                self.uploads.append((repo_id, name))
        url = type("Url", (), {"url": f"hub://{repo_id}"})()
        return type("CommitInfo", (), {"repo_url": url})()

    def hf_hub_download(self, repo_id, filename, **kwargs):
        path = self.store / repo_id / filename
        if not path.is_file():
            raise FileNotFoundError(path)
        return str(path)


def test_push_to_hub_uploads_config_weights_and_processors_and_loads_back(stage_checkpoints, tmp_path, monkeypatch):
    import lerobot.utils.hub

    import lerobot_slotwm.checkpoints
    from lerobot_slotwm.processor_slotwm import make_slotwm_pre_post_processors

    root, _, policies = stage_checkpoints
    hub = RecordingHub(tmp_path / "hub")
    monkeypatch.setattr(lerobot.utils.hub, "HfApi", hub.api)
    monkeypatch.setattr(lerobot_slotwm.checkpoints, "hf_hub_download", hub.hf_hub_download)

    policy = policies["action_decoder"]
    policy.push_to_hub("user/slotwm-tiny")
    for processor in make_slotwm_pre_post_processors(policy.config, dataset_stats=None):
        processor.push_to_hub("user/slotwm-tiny")
    received = {name for repo, name in hub.uploads if repo == "user/slotwm-tiny"}
    assert {"config.json", "model.safetensors", "policy_preprocessor.json", "policy_postprocessor.json"} <= received

    loaded = SlotWMPolicy.from_pretrained(hub.store / "user/slotwm-tiny")
    for name, tensor in policy.state_dict().items():
        assert torch.equal(loaded.state_dict()[name], tensor), name
    # A later stage can start from a hub id as well as from a folder.
    continued = SlotWMPolicy(make_config("action_decoder", policy.config.text_encoder, init_from="user/slotwm-tiny"))
    assert torch.equal(continued.world_model.slot_out.weight, policy.world_model.slot_out.weight)
