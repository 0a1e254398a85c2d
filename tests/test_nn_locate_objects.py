"""Finding the blocks and the pusher in a frame against the empty scene: on drawn frames with known answers, and on
our simulator's renders against the positions it reports."""

import numpy as np
import pytest
import torch

from lerobot_slotwm.nn.locate_objects import hue, locate_objects

SIZE = 32
GREY = -0.6  # the board, in SAVi's [-1, 1]
COLOURS = {"red": (1.0, -0.2, -0.2), "yellow": (1.0, 1.0, -0.2), "green": (-0.2, 1.0, -0.2), "blue": (-0.2, -0.2, 1.0)}


def board() -> torch.Tensor:
    return torch.full((3, SIZE, SIZE), GREY)


def draw_square(frame: torch.Tensor, colour: tuple, row: int, column: int, side: int = 3) -> tuple[float, float]:
    frame[:, row : row + side, column : column + side] = torch.tensor(colour)[:, None, None]
    return ((row + side / 2) / SIZE, (column + side / 2) / SIZE)


def draw_arm(frame: torch.Tensor, column: int, tip_row: int) -> tuple[float, float]:
    """A light grey bar from the top edge down to `tip_row` (its last pixel row), 2 px wide."""
    frame[:, : tip_row + 1, column : column + 2] = 0.6
    return ((tip_row - 1 + 0.5) / SIZE, (column + 1) / SIZE)  # the mean of its 3 lowest rows


def test_hue_of_the_primary_colours():
    rgb = torch.tensor([[1.0, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [0.5, 0.5, 0.5]])
    assert torch.allclose(hue(rgb), torch.tensor([0, 1 / 6, 1 / 3, 2 / 3, 5 / 6, 0]), atol=1e-6)


def test_blocks_come_out_in_order_of_hue_and_the_pusher_last():
    frame = board()
    corners = {"blue": (4, 4), "red": (20, 6), "green": (8, 22), "yellow": (24, 24)}
    truth = {name: draw_square(frame, COLOURS[name], *corner) for name, corner in corners.items()}
    pusher = draw_arm(frame, column=14, tip_row=17)
    found = locate_objects(frame[None], board(), num_blocks=4).positions[0]
    expected = torch.tensor([truth["red"], truth["yellow"], truth["green"], truth["blue"], pusher])
    assert found.shape == (5, 2)
    assert torch.allclose(found, expected, atol=1e-5)


def test_touching_blocks_of_different_colours_stay_apart():
    frame = board()
    red = draw_square(frame, COLOURS["red"], 10, 10)
    green = draw_square(frame, COLOURS["green"], 10, 13)  # shares an edge with the red one
    found = locate_objects(frame[None], board(), num_blocks=2).positions[0]
    assert torch.allclose(found[:2], torch.tensor([red, green]), atol=1e-5)


def test_objects_not_found_get_the_frames_centre():
    frame = board()
    red = draw_square(frame, COLOURS["red"], 2, 2)
    located = locate_objects(frame[None], board(), num_blocks=3)  # one block on the board, no arm
    assert torch.allclose(located.positions[0, 0], torch.tensor(red), atol=1e-5)
    assert torch.equal(located.positions[0, 1:], torch.full((3, 2), 0.5))
    assert located.found[0].tolist() == [True, False, False, False]
    assert located.hues[0, 0] == pytest.approx(hue(torch.tensor([1.0, 0.4, 0.4])).item(), abs=1e-6)
    assert located.hues[0, 1:].isnan().all()


def test_in_later_frames_each_block_keeps_the_place_of_its_first_frame_hue():
    first, later = board(), board()
    for frame, corners in ((first, [(4, 4), (20, 20), (4, 20)]), (later, [(10, 10), (26, 26)])):
        for name, corner in zip(("red", "green", "blue"), corners, strict=False):  # blue is hidden later
            draw_square(frame, COLOURS[name], *corner)
    reference = locate_objects(first[None], board(), num_blocks=3)
    located = locate_objects(later[None], board(), num_blocks=3, hues=reference.hues)
    # Sorted by hue alone, green would take blue's place; matched by hue, the hidden blue's place stays empty.
    assert located.found[0, :3].tolist() == [True, True, False]
    assert torch.allclose(located.positions[0, :2], torch.tensor([[11.5, 11.5], [27.5, 27.5]]) / SIZE, atol=1e-5)


def test_mismatched_background_is_refused():
    with pytest.raises(ValueError, match=r"frames \(B, 3, H, W\) and a background \(3, H, W\) of the same size"):
        locate_objects(board()[None], torch.zeros(3, SIZE + 1, SIZE), num_blocks=4)


def test_in_our_simulator_it_finds_what_the_simulator_reports():
    """A physical fact of our renders: against the rendered empty scene, the blocks and the pusher are found within
    about a pixel of the positions the simulator reports, in hue order (red, yellow, green, blue)."""
    from lerobot_slotwm.nn.pixels import frames_from_uint8, to_savi_range
    from lerobot_slotwm.sim.env import LanguageTableEnv
    from lerobot_slotwm.sim.scene import render_empty_scene

    size = 64
    env = LanguageTableEnv(task="block2block", blocks="4", render_height=size, render_width=size)
    background = to_savi_range(frames_from_uint8(render_empty_scene(size, size)))
    by_hue = [0, 3, 2, 1, 4]  # the block set is red, blue, green, yellow; then the pusher
    errors = []
    try:
        for seed in range(6):
            observation, _ = env.reset(seed=seed)
            frame = to_savi_range(frames_from_uint8(observation["pixels"]["rgb"]))
            found = locate_objects(frame[None], background, num_blocks=4).positions[0].numpy()
            errors.append(np.linalg.norm(found - observation["object_locations"][by_hue], axis=1))
    finally:
        env.close()
    errors = np.concatenate(errors)
    assert np.median(errors) < 1.5 / size, errors
    assert np.mean(errors < 3 / size) >= 0.9, errors
