"""Whether the world model's imagination follows the words: counterfactual instructions, the scores on constructed
slots, and `slotwm-quality world-model`'s instruction_following on tiny random checkpoints."""

import json
import math
from itertools import combinations

import numpy as np
import pytest
import torch
from tiny_models import HISTORY, ROLLOUT, tiny_savi, tiny_slotwm_config

from lerobot_slotwm.modeling_slotwm import SlotWMPolicy
from lerobot_slotwm.quality.cli import main
from lerobot_slotwm.quality.episodes import counterfactual_goal, named_blocks, render_episodes
from lerobot_slotwm.quality.imagination import (
    MIN_BLOCK_MOTION,
    START_KINDS,
    most_moved_block,
    ratio_interval,
    real_most_moved_block,
    score_instruction_pair,
    summarise_instruction_following,
)
from lerobot_slotwm.sim.blocks import block_colour, block_shape
from lerobot_slotwm.sim.env import LanguageTableEnv
from lerobot_slotwm.sim.tasks import FAMILIES, MIN_START_PAIR_DISTANCE

# --- counterfactual instructions ----------------------------------------------------------------------------------


@pytest.mark.parametrize("family", FAMILIES)
def test_counterfactual_pushes_another_block_with_a_valid_instruction_of_the_family(family):
    env = LanguageTableEnv(task=family, blocks="4", render_height=16, render_width=16)
    try:
        for seed in (100_000, 100_001):
            env.reset(seed=seed)
            goal, blocks = env.goal, tuple(env.scene.block_names)
            counterfactual = counterfactual_goal(goal, blocks, seed)
            assert counterfactual is not None, (family, seed, goal.instruction)
            assert counterfactual.family == family and counterfactual.pushed in blocks
            assert counterfactual.pushed != goal.pushed and counterfactual.instruction != goal.instruction
            # Not met at the start, and the words name the block it pushes (as describe_block words it).
            assert not counterfactual.is_success(goal.start)
            words = counterfactual.instruction.split()
            assert block_colour(counterfactual.pushed) in words or block_shape(counterfactual.pushed) in words
            # The same draw every run.
            assert counterfactual_goal(goal, blocks, seed).instruction == counterfactual.instruction
            if family == "block2block":
                # Two blocks the true instruction does not name, far enough apart to be a pair: then it names neither.
                others = [block for block in blocks if block not in named_blocks(goal, blocks)]
                apart = any(
                    np.linalg.norm(goal.start[a] - goal.start[b]) >= MIN_START_PAIR_DISTANCE
                    for a, b in combinations(others, 2)
                )
                if apart:
                    assert not named_blocks(counterfactual, blocks) & named_blocks(goal, blocks)
    finally:
        env.close()


def test_the_counterfactual_plays_in_the_same_scene_and_the_arm_goes_elsewhere():
    """The oracle under the counterfactual goal starts from the episode's very first frame, then its frames part from
    the episode's own: the pusher heads for another block."""
    episodes = list(render_episodes("block2block", "4", 32, [100_000, 100_001], 12, False, counterfactual_frames=12))
    for episode in episodes:
        other = episode.counterfactual_frames
        assert other is not None and other.shape == episode.frames.shape
        assert np.array_equal(other[0], episode.frames[0])
        assert not np.array_equal(other[-1], episode.frames[-1])
    assert all(
        episode.counterfactual_frames is None for episode in render_episodes("block2block", "4", 32, [100_000], 3)
    )


# --- the scores on constructed slots ------------------------------------------------------------------------------


def test_most_moved_block_looks_at_block_slots_only_and_real_motion_needs_a_threshold():
    last = torch.zeros(5, 4)  # 3 blocks, the pusher, the background
    rollout = torch.zeros(2, 5, 4)
    rollout[:, 1, 0] = torch.tensor([0.3, 0.5])  # block 1 moves most among the blocks...
    rollout[:, 2, 0] = torch.tensor([0.0, 0.6])  # (block 2 only at the end: less on mean over the steps)
    rollout[:, 3:] = 5.0  # ...though the pusher's and background's slots move far more
    assert most_moved_block(rollout, last, num_blocks=3) == 1
    locations = np.zeros((3, 4, 2), dtype=np.float32)  # last seen frame, then 2 future frames
    locations[1:, 2, 0] = 2 * MIN_BLOCK_MOTION
    locations[1:, 0, 1] = MIN_BLOCK_MOTION
    locations[1:, 3] = 0.5  # the pusher moves most, but is no block
    assert real_most_moved_block(locations, num_blocks=3) == 2
    locations[1:, 2, 0] = locations[1:, 0, 1] = 0.5 * MIN_BLOCK_MOTION
    assert real_most_moved_block(locations, num_blocks=3) is None


def test_instruction_scores_and_accuracies_on_constructed_episodes():
    real, last = torch.zeros(2, 3, 4), torch.ones(3, 4)
    scores = score_instruction_pair(
        real, last, true=torch.full((2, 3, 4), 0.5), counterfactual=torch.full((2, 3, 4), 0.8)
    )
    assert scores["slot_error"] == pytest.approx({"true": 0.25, "counterfactual": 0.64, "copy_last": 1.0})
    assert scores["imagined_motion"] == pytest.approx(0.5 * math.sqrt(24))
    assert scores["instruction_change"] == pytest.approx(0.3 * math.sqrt(24))

    def block_names(real_most_moved, true_most_moved, counterfactual_most_moved):
        return {
            "named": "red_moon", "counterfactual_named": "blue_cube", "real_most_moved": real_most_moved,
            "true_most_moved": true_most_moved, "counterfactual_most_moved": counterfactual_most_moved,
        }  # fmt: skip

    records = [
        {**scores, "blocks": block_names("red_moon", "red_moon", "blue_cube")},
        {**scores, "blocks": block_names("green_star", "red_moon", "green_star")},
        {**scores, "blocks": block_names(None, "blue_cube", "blue_cube")},  # no block really moved
    ]
    records[2]["slot_error"] = {"true": 0.4, "counterfactual": 0.4, "copy_last": 0.4}
    summary = summarise_instruction_following(records, identity=True)
    assert summary["episodes"] == 3
    assert summary["slot_error"] == pytest.approx({"true": 0.3, "counterfactual": 1.68 / 3, "copy_last": 2.4 / 3})
    assert summary["ratio_true_to_counterfactual"] == pytest.approx(0.3 / (1.68 / 3))
    low, high = summary["ratio_interval_95"]
    assert 0.25 / 0.64 - 1e-6 <= low < summary["ratio_true_to_counterfactual"] < high <= 1.0 + 1e-6  # episodes extremes
    assert summary["instruction_gain"] == pytest.approx((1.68 / 3 - 0.3) / (2.4 / 3))
    assert summary["motion_change"] == pytest.approx(0.6)
    moved = summary["most_moved_block"]
    assert moved["episodes_with_block_motion"] == 2
    assert moved["true"] == pytest.approx({"is_real_most_moved": 0.5, "is_named": 2 / 3})
    assert moved["counterfactual"] == pytest.approx({"is_real_most_moved": 0.5, "is_named": 2 / 3})
    assert summarise_instruction_following(records, identity=False)["most_moved_block"] is None


# --- the CLI on tiny random checkpoints ---------------------------------------------------------------------------


def _world_model_checkpoint(root, tiny_t5, savi=None, deaf=False):
    """A tiny random world_model checkpoint; `deaf`: its text projection's weights zeroed, so it ignores the words."""
    torch.manual_seed(0)
    SlotWMPolicy(tiny_slotwm_config("savi", tiny_t5, savi=savi)).save_pretrained(root / "savi")
    policy = SlotWMPolicy(tiny_slotwm_config("world_model", tiny_t5, init_from=root / "savi", savi=savi))
    if deaf:
        torch.nn.init.zeros_(policy.world_model.text_in.weight)
    policy.save_pretrained(root / "world_model")
    return root / "world_model"


def _report(checkpoint, tiny_t5, out, capsys) -> tuple[dict, str]:
    argv = ["world-model", "--checkpoint", str(checkpoint), "--out", str(out), "--episodes", "2"]
    assert main([*argv, "--moving-start-frame", "2", "--text-encoder", tiny_t5, "--device", "cpu"]) == 0
    return json.loads((out / "metrics.json").read_text())["instruction_following"], capsys.readouterr().out


def test_world_model_report_scores_instruction_following_from_both_starts(tiny_t5, tmp_path, capsys):
    following, printed = _report(_world_model_checkpoint(tmp_path, tiny_t5), tiny_t5, tmp_path / "out", capsys)
    assert following["episodes_without_counterfactual"] == []
    assert following["static_start"]["history_frames"] == [0] * HISTORY
    assert following["static_start"]["future_frames"] == list(range(1, 1 + ROLLOUT))
    assert following["moving_start"]["history_frames"] == list(range(2, 2 + HISTORY))
    assert following["moving_start"]["future_frames"] == list(range(2 + HISTORY, 2 + HISTORY + ROLLOUT))
    for kind in START_KINDS:
        scores = following[kind]
        assert scores["episodes"] == len(scores["per_episode"]) == 2
        assert all(value > 0 for value in scores["slot_error"].values())
        # A random model with nonzero text weights: another instruction moves the imagined slots elsewhere.
        assert scores["motion_change"] > 0 and scores["ratio_true_to_counterfactual"] != 1
        assert scores["most_moved_block"] is None  # an unconditioned SAVi's slots have no identity
        for episode in scores["per_episode"]:
            assert episode["counterfactual"] != episode["instruction"]
    # From the static start the oracle also played the other instruction: the words change the real future too.
    static = following["static_start"]
    assert static["episodes_with_real_counterfactual"] == 2 and static["real_motion_change"] > 0
    assert static["imagined_to_real_instruction_change"] > 0
    assert "real_motion_change" not in following["moving_start"]
    assert (
        "instruction following" in printed
        and "imagined / real change" in printed
        and "static start" in printed
        and "moving start" in printed
    )


def test_a_world_model_deaf_to_the_instruction_gains_nothing_from_it(tiny_t5, tmp_path, capsys):
    # A conditioned SAVi (4 blocks and the pusher, then one learned slot): slot i is block i.
    savi = tiny_savi(num_slots=6, num_conditioned_slots=5)
    checkpoint = _world_model_checkpoint(tmp_path, tiny_t5, savi=savi, deaf=True)
    following, _ = _report(checkpoint, tiny_t5, tmp_path / "out", capsys)
    for kind in START_KINDS:
        scores = following[kind]
        assert scores["ratio_true_to_counterfactual"] == 1.0 and scores["instruction_gain"] == 0.0
        assert scores["motion_change"] == 0.0 and scores["slot_error"]["true"] > 0
        if kind == "static_start":  # the world reacts to the words, the deaf imagination not at all
            assert scores["real_motion_change"] > 0 and scores["imagined_to_real_instruction_change"] == 0.0
        moved = scores["most_moved_block"]
        assert 0 <= moved["episodes_with_block_motion"] <= 2
        for episode in scores["per_episode"]:
            blocks = episode["blocks"]
            assert blocks["true_most_moved"] == blocks["counterfactual_most_moved"]
            assert blocks["named"] != blocks["counterfactual_named"]
        # The same block slot moves most under both instructions, and they name different blocks: at most one is right.
        assert moved["true"]["is_named"] + moved["counterfactual"]["is_named"] <= 1


def test_world_model_report_refuses_a_negative_moving_start_frame(tmp_path, capsys):
    argv = ["world-model", "--checkpoint", str(tmp_path / "unused"), "--out", str(tmp_path / "out")]
    assert main([*argv, "--moving-start-frame", "-1"]) == 1
    assert "--moving-start-frame must be >= 0, got -1" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_ratio_interval_narrows_with_episodes_and_vanishes_when_they_agree():
    rng = np.random.default_rng(1)
    true, counterfactual = rng.uniform(0.1, 1.0, 400), rng.uniform(0.5, 1.5, 400)
    few, many = (
        ratio_interval(list(true[:30]), list(counterfactual[:30])),
        ratio_interval(list(true), list(counterfactual)),
    )
    assert many[1] - many[0] < few[1] - few[0]
    assert many[0] < true.sum() / counterfactual.sum() < many[1]
    assert ratio_interval([0.2] * 5, [0.4] * 5) == pytest.approx([0.5, 0.5])
    assert all(math.isnan(v) for v in ratio_interval([], []))
