"""Slot quality scores on hand-made masks and images, and `slotwm-quality` end to end on tiny random checkpoints."""

import json
import math
import shutil

import numpy as np
import pytest
import torch
from PIL import Image
from tiny_models import HISTORY, ROLLOUT, tiny_savi, tiny_slotwm_config

from lerobot_slotwm.modeling_slotwm import SlotWMPolicy
from lerobot_slotwm.quality.cli import main
from lerobot_slotwm.quality.episodes import HeldOutEpisode, ObjectLabeller
from lerobot_slotwm.quality.metrics import fg_ari, mean_best_overlap, psnr, ssim
from lerobot_slotwm.quality.savi_report import score_episode

# --- FG-ARI and mBO -----------------------------------------------------------------------------------------------

# Two objects (1, 2) on background (0), 4 x 6 pixels.
TRUE = np.array(
    [
        [0, 0, 0, 0, 0, 0],
        [0, 1, 1, 0, 2, 2],
        [0, 1, 1, 0, 2, 2],
        [0, 0, 0, 0, 0, 0],
    ]
)
FOREGROUND = TRUE > 0


def test_fg_ari_is_one_for_the_true_objects_under_any_slot_numbering():
    assert fg_ari(TRUE, TRUE, FOREGROUND) == pytest.approx(1.0)
    permuted = np.choose(TRUE, [5, 9, 3])  # background -> 5, object 1 -> 9, object 2 -> 3
    assert fg_ari(TRUE, permuted, FOREGROUND) == pytest.approx(1.0)


def test_fg_ari_does_not_look_at_background_pixels():
    pred = TRUE.copy()
    pred[~FOREGROUND] = np.arange((~FOREGROUND).sum()) % 3  # background split any which way, even into objects' slots
    assert fg_ari(TRUE, pred, FOREGROUND) == pytest.approx(1.0)


def test_fg_ari_is_zero_when_every_pixel_is_in_one_slot():
    assert fg_ari(TRUE, np.zeros_like(TRUE), FOREGROUND) == pytest.approx(0.0)


def test_fg_ari_hand_computed_value():
    # true groups {a a a}{b b b}, predicted {a a}{a b}{b b}: index 2, expected 6*3/15, max 4.5 -> 0.8 / 3.3 = 8/33.
    true = np.array([0, 0, 0, 1, 1, 1])
    pred = np.array([0, 0, 1, 1, 2, 2])
    assert fg_ari(true, pred, np.ones(6, dtype=bool)) == pytest.approx(8 / 33)


def test_fg_ari_agrees_with_scikit_learn_on_random_labels():
    metrics = pytest.importorskip("sklearn.metrics")
    rng = np.random.default_rng(0)
    true, pred = rng.integers(0, 4, (3, 10, 10)), rng.integers(0, 5, (3, 10, 10))
    foreground = rng.random((3, 10, 10)) > 0.4
    expected = metrics.adjusted_rand_score(true[foreground], pred[foreground])
    assert fg_ari(true, pred, foreground) == pytest.approx(expected)


def test_mean_best_overlap_known_values():
    assert mean_best_overlap(TRUE, TRUE, FOREGROUND) == pytest.approx(1.0)
    # One slot over object 1's left column and the two background pixels below it: IoU 2/6 with object 1, the rest
    # of object 1 in the background's slot (IoU 2/18); object 2 found exactly. mBO = (1/3 + 1) / 2.
    pred = TRUE.copy()
    pred[:, 1] = [7, 7, 7, 7]
    pred[1:3, 2] = 0
    assert mean_best_overlap(TRUE, pred, FOREGROUND) == pytest.approx((2 / 6 + 1) / 2)
    # Everything in one slot: each object's IoU is its area over the whole image.
    assert mean_best_overlap(TRUE, np.zeros_like(TRUE), FOREGROUND) == pytest.approx(4 / 24)


def test_segmentation_scores_without_foreground_are_nan_and_shapes_must_agree():
    nothing = np.zeros_like(FOREGROUND)
    assert math.isnan(fg_ari(TRUE, TRUE, nothing))
    assert math.isnan(mean_best_overlap(TRUE, TRUE, nothing))
    with pytest.raises(ValueError, match="one shape"):
        fg_ari(TRUE, TRUE[:2], FOREGROUND)


# --- PSNR and SSIM ------------------------------------------------------------------------------------------------


def test_psnr_of_identical_images_is_infinite_and_of_known_noise_is_known():
    rng = torch.Generator().manual_seed(0)
    image = 0.2 + 0.6 * torch.rand(2, 3, 16, 16, generator=rng)
    assert torch.isinf(psnr(image, image)).all()
    signs = torch.randint(0, 2, image.shape, generator=rng) * 2 - 1
    noisy = image + 0.05 * signs  # squared error exactly 0.0025 everywhere
    assert psnr(noisy, image) == pytest.approx([-20 * math.log10(0.05)] * 2, abs=1e-4)
    assert psnr(torch.full((3, 8, 8), 0.6), torch.full((3, 8, 8), 0.5)).item() == pytest.approx(20.0, abs=1e-4)


def test_ssim_identical_is_one_constant_images_follow_the_formula_and_more_noise_scores_lower():
    rng = torch.Generator().manual_seed(1)
    image = torch.rand(2, 3, 24, 24, generator=rng)
    assert ssim(image, image) == pytest.approx([1.0, 1.0], abs=1e-6)
    # Two flat images a, b: no variance, so SSIM = (2ab + C1) / (a^2 + b^2 + C1) with C1 = 0.01^2.
    a, b, c1 = 0.5, 0.6, 0.01**2
    flat = ssim(torch.full((3, 16, 16), a), torch.full((3, 16, 16), b)).item()
    assert flat == pytest.approx((2 * a * b + c1) / (a * a + b * b + c1), abs=1e-6)
    noise = torch.randn(image.shape, generator=rng)
    slightly, badly = ssim(image + 0.05 * noise, image), ssim(image + 0.3 * noise, image)
    assert (badly < slightly).all() and (slightly < 1).all()
    assert torch.allclose(ssim(image + 0.3 * noise, image), ssim(image, image + 0.3 * noise))


def test_ssim_needs_images_as_large_as_its_window():
    with pytest.raises(ValueError, match="at least 11x11"):
        ssim(torch.rand(3, 8, 8), torch.rand(3, 8, 8))


# --- from the simulator's segmentation to scores -----------------------------------------------------------------


def test_object_labeller_makes_the_arm_one_object_and_board_floor_background():
    names = {-1: "background", 7: "floor", 6: "board", 4: "arm", 5: "arm", 0: "red_moon", 1: "blue_cube"}
    labeller = ObjectLabeller(names)
    assert labeller.object_names == ("arm", "red_moon", "blue_cube")
    body_ids = np.array([[-1, 7, 6], [4, 5, 0], [1, 1, 6]])
    assert labeller(body_ids).tolist() == [[0, 0, 0], [1, 1, 2], [3, 3, 0]]


def test_slots_that_are_exactly_the_objects_score_one():
    scene = np.kron(TRUE, np.ones((3, 3), dtype=TRUE.dtype))  # 12 x 18: large enough for SSIM's window
    labels = np.stack([scene, np.roll(scene, 1, axis=1)])  # two frames, the objects move right
    frames = np.zeros((2, *scene.shape, 3), dtype=np.uint8)
    episode = HeldOutEpisode(
        seed=0, instruction="", frames=frames, labels=labels, object_names=("a", "b"),
        object_locations=np.zeros((2, 2, 2), dtype=np.float32),
    )  # fmt: skip
    masks = torch.nn.functional.one_hot(torch.from_numpy(labels), 3).permute(0, 3, 1, 2).float()  # slot k = label k
    scores = score_episode(episode, torch.zeros(2, 3, *scene.shape), masks)
    for name in ("fg_ari", "fg_ari_per_frame", "mbo", "mbo_per_frame"):
        assert scores[name] == pytest.approx(1.0), name
    # The same slots swapping objects between frames: each frame is perfect, the episode is not.
    swapped = masks.clone()
    swapped[1] = masks[1][[0, 2, 1]]
    scores = score_episode(episode, torch.zeros(2, 3, *scene.shape), swapped)
    assert scores["fg_ari_per_frame"] == pytest.approx(1.0) and scores["fg_ari"] < 0.5
    assert "location_error" not in scores  # no read-out given: a SAVi without the position loss


def test_location_error_is_the_read_outs_distance_from_the_true_locations_per_frame():
    locations = np.array([[[0.2, 0.3], [0.5, 0.5]], [[0.25, 0.3], [0.5, 0.6]]], dtype=np.float32)  # 2 frames, 2 objects
    labels = np.zeros((2, 12, 18), dtype=np.int64)
    episode = HeldOutEpisode(
        seed=0, instruction="", frames=np.zeros((2, 12, 18, 3), dtype=np.uint8), labels=labels,
        object_names=("a", "b"), object_locations=locations,
    )  # fmt: skip
    read_out = locations.copy()
    read_out[1, 0] += [0.1, -0.3]  # the first slot drifts in the second frame
    masks = torch.ones(2, 2, 12, 18) / 2
    tracked = locations.copy()
    tracked[1, 1] += [0.0, 0.2]  # the second slot's tracked position is off in the second frame
    scores = score_episode(episode, torch.zeros(2, 3, 12, 18), masks, read_out, tracked)
    assert scores["location_error_by_frame"] == pytest.approx([0.0, (0.1 + 0.3) / 4])
    assert scores["tracking_error_by_frame"] == pytest.approx([0.0, 0.2 / 4])
    assert scores["tracking_error_by_object"] == pytest.approx([0.0, 0.2 / 4])
    assert scores["location_error"] == pytest.approx(0.05)
    assert scores["location_error_by_object"] == pytest.approx([(0.1 + 0.3) / 4, 0.0])
    # Holding frame 0's locations: the first object moved 0.05 in y, the second 0.1 in x, in the second frame.
    assert scores["still_error_by_object"] == pytest.approx([0.05 / 4, 0.1 / 4])
    assert episode.first_object_locations.tolist() == locations[0].tolist()


# --- the CLI on tiny random checkpoints ---------------------------------------------------------------------------

tiny_config = tiny_slotwm_config


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory, tiny_t5):
    torch.manual_seed(0)
    root = tmp_path_factory.mktemp("quality_checkpoints")
    SlotWMPolicy(tiny_config("savi", tiny_t5)).save_pretrained(root / "savi")
    SlotWMPolicy(tiny_config("world_model", tiny_t5, init_from=root / "savi")).save_pretrained(root / "world_model")
    decoder = SlotWMPolicy(tiny_config("action_decoder", tiny_t5, init_from=root / "world_model"))
    decoder.save_pretrained(root / "action_decoder")
    return root


def test_savi_report_writes_scores_in_range_and_pictures(checkpoints, tmp_path):
    out = tmp_path / "savi_quality"
    argv = ["savi", "--checkpoint", str(checkpoints / "savi"), "--out", str(out), "--episodes", "2", "--frames", "4"]
    assert main([*argv, "--picture-rows", "3", "--device", "cpu"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["stage"] == "savi" and metrics["seeds"] == [100000, 100001]
    assert len(metrics["per_episode"]) == 2
    for scores in [metrics, *metrics["per_episode"]]:
        assert -1 <= scores["fg_ari"] <= 1 and -1 <= scores["fg_ari_per_frame"] <= 1
        assert 0 <= scores["mbo"] <= 1 and 0 <= scores["mbo_per_frame"] <= 1
        assert 0 < scores["psnr"] < 60 and -1 <= scores["ssim"] <= 1
    assert Image.open(out / "slots.png").size[0] > Image.open(out / "slots.png").size[1]  # 7 columns, 3 rows
    assert Image.open(out / "slots.gif").n_frames == 4
    assert sorted(p.name for p in out.parent.iterdir()) == ["savi_quality"]  # no staging folder left behind


def test_savi_report_runs_a_conditioned_savi_from_each_episodes_first_object_locations(tiny_t5, tmp_path):
    # The report's default block set has 4 blocks: 5 slots start from the blocks' and the pusher's locations, 1
    # (board, floor) is learned.
    torch.manual_seed(0)
    savi = tiny_savi(num_slots=6, num_conditioned_slots=5, position_loss_weight=1.0, position_tracking=True)
    SlotWMPolicy(tiny_config("savi", tiny_t5, savi=savi)).save_pretrained(tmp_path / "conditioned_savi")
    out = tmp_path / "savi_quality"
    argv = ["savi", "--checkpoint", str(tmp_path / "conditioned_savi"), "--out", str(out), "--episodes", "1"]
    assert main([*argv, "--frames", "2", "--device", "cpu"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["num_slots"] == 6 and -1 <= metrics["fg_ari"] <= 1 and 0 < metrics["psnr"] < 60
    # Its position read-out is scored against the simulator's locations, frame by frame.
    assert len(metrics["location_error_by_frame"]) == 2 and metrics["location_error"] > 0
    assert len(metrics["location_error_by_object"]) == len(metrics["still_error_by_object"]) == 5
    # And so are its tracked positions.
    assert len(metrics["tracking_error_by_frame"]) == 2 and len(metrics["tracking_error_by_object"]) == 5
    assert 0 < metrics["tracking_error"] < 1


@pytest.mark.parametrize("stage", ["world_model", "action_decoder"])
def test_world_model_report_scores_every_rollout_step(checkpoints, tiny_t5, tmp_path, stage):
    out = tmp_path / "imagination"
    argv = ["world-model", "--checkpoint", str(checkpoints / stage), "--out", str(out), "--episodes", "1"]
    assert main([*argv, "--text-encoder", tiny_t5, "--device", "cpu"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["stage"] == stage and metrics["steps"] == ROLLOUT and metrics["history"] == HISTORY
    prediction = metrics["per_step"]["prediction"]
    assert {key: len(values) for key, values in prediction.items()} == {"psnr": 2, "ssim": 2, "slot_mse": 2}
    assert all(0 < value < 60 for value in prediction["psnr"]) and all(-1 <= v <= 1 for v in prediction["ssim"])
    assert all(value > 0 for value in prediction["slot_mse"])
    assert set(metrics["per_step"]) == {"prediction", "savi_reconstruction", "copy_last_frame"}
    assert metrics["mean"]["prediction"]["psnr"] == pytest.approx(np.mean(prediction["psnr"]))
    assert Image.open(out / "imagination.png").size[0] > 0
    assert Image.open(out / "imagination.gif").n_frames == HISTORY + ROLLOUT


def test_world_model_report_refuses_a_savi_checkpoint(checkpoints, tmp_path, capsys):
    argv = ["world-model", "--checkpoint", str(checkpoints / "savi"), "--out", str(tmp_path / "out")]
    assert main(argv) == 1
    error = capsys.readouterr().err
    assert "stage 'savi' checkpoint, which has no world model" in error and "action_decoder" in error
    assert not (tmp_path / "out").exists()


def test_reports_keep_what_out_holds_and_name_a_missing_checkpoint(checkpoints, tmp_path, capsys):
    out = tmp_path / "earlier"
    out.mkdir()
    (out / "metrics.json").write_text("{}")
    assert main(["savi", "--checkpoint", str(checkpoints / "savi"), "--out", str(out)]) == 1
    assert "already holds files" in capsys.readouterr().err
    assert (out / "metrics.json").read_text() == "{}"
    assert main(["savi", "--checkpoint", str(tmp_path / "no" / "such"), "--out", str(tmp_path / "x")]) == 1
    assert "--checkpoint" in capsys.readouterr().err


def test_overwrite_replaces_only_the_reports_own_files(checkpoints, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(checkpoints / "savi", out / "checkpoint")  # the checkpoint being scored lies inside --out
    (out / "notes.txt").write_text("keep me")
    (out / "metrics.json").write_text("{}")  # an earlier report's
    (out / "slots.png").write_bytes(b"old picture")
    checkpoint_files = {p.name: p.read_bytes() for p in (out / "checkpoint").iterdir()}
    argv = ["savi", "--checkpoint", str(out / "checkpoint"), "--out", str(out), "--episodes", "1", "--frames", "2"]
    assert main([*argv, "--device", "cpu", "--overwrite"]) == 0
    assert json.loads((out / "metrics.json").read_text())["stage"] == "savi"
    assert Image.open(out / "slots.png").size[0] > 0 and Image.open(out / "slots.gif").n_frames == 2
    assert {p.name: p.read_bytes() for p in (out / "checkpoint").iterdir()} == checkpoint_files
    assert (out / "notes.txt").read_text() == "keep me"
    report = ["metrics.json", "slots.gif", "slots.png"]
    assert sorted(p.name for p in out.iterdir()) == sorted(["checkpoint", "notes.txt", *report])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]  # no staging or replaced folder left behind


def test_slots_found_in_the_pixels_are_matched_to_the_blocks_they_start_on():
    """The scores that compare slots with objects must know which block each slot holds: given positions keep the
    simulator's order, found ones come in order of hue (red, yellow, green, blue for the seen blocks' red, blue,
    green, yellow)."""
    from lerobot_slotwm.nn.pixels import frames_from_uint8, to_savi_range
    from lerobot_slotwm.nn.savi import SAVi
    from lerobot_slotwm.quality.checkpoints import slot_objects
    from lerobot_slotwm.sim.env import LanguageTableEnv
    from lerobot_slotwm.sim.scene import render_empty_scene

    options = dict(image_size=64, num_slots=6, num_conditioned_slots=5, static_learned_slots=True,
                   static_slot_background=True)  # fmt: skip
    env = LanguageTableEnv(task="block2block", blocks="4", render_height=64, render_width=64)
    try:
        observation, _ = env.reset(seed=3)
    finally:
        env.close()
    frame, locations = observation["rgb"], observation["object_locations"]
    given = SAVi(tiny_savi(**options))
    assert slot_objects(given, frame, locations) == [0, 1, 2, 3, 4]
    found = SAVi(tiny_savi(**options, first_slots_from_pixels=True))
    found.set_background(to_savi_range(frames_from_uint8(render_empty_scene(64, 64))))
    assert slot_objects(found, frame, locations) == [0, 3, 2, 1, 4]
    assert slot_objects(SAVi(tiny_savi()), frame, locations) is None
