"""Language-Table task families: naming, wording, goal sampling and success on hand-placed layouts."""

import re

import numpy as np
import pytest

from lerobot_slotwm.sim import tasks

FOUR_BLOCKS = ("red_moon", "blue_cube", "green_star", "yellow_pentagon")
EIGHT_BLOCKS = (
    "red_moon",
    "red_pentagon",
    "blue_moon",
    "blue_cube",
    "green_cube",
    "green_star",
    "yellow_star",
    "yellow_pentagon",
)
VERB = "(push|move|slide|put) the"


def xy(x, y):
    return np.array([x, y])


def names_drawn(block, blocks_on_table, draws=60):
    rng = np.random.default_rng(0)
    return {tasks.describe_block(block, blocks_on_table, rng) for _ in range(draws)}


def sample_where(family, blocks, positions, accept, success_threshold=None):
    """The first goal over seeds 0..299 that `accept`s: tests pin down which block/direction was drawn."""
    for seed in range(300):
        goal = tasks.sample_goal(family, blocks, positions, np.random.default_rng(seed), success_threshold)
        if goal is not None and accept(goal):
            return goal
    raise AssertionError(f"no accepted {family} goal in 300 seeds")


def random_layout(rng, blocks, with_pole):
    names = blocks + ((tasks.POLE,) if with_pole else ())
    return {name: rng.uniform(tasks.RESET_MIN_XY, tasks.RESET_MAX_XY) for name in names}


# --- naming ---------------------------------------------------------------------------------------


def test_naming_with_four_blocks_allows_colour_shape_and_both_short_forms():
    assert names_drawn("red_moon", FOUR_BLOCKS) == {"red moon", "red block", "moon"}


def test_naming_with_eight_blocks_only_uses_colour_and_shape():
    for block in EIGHT_BLOCKS:
        colour, shape = block.split("_")
        assert names_drawn(block, EIGHT_BLOCKS) == {f"{colour} {shape}"}


def test_naming_drops_the_short_form_whose_word_is_shared():
    # red is unique here but there are two moons.
    assert names_drawn("red_moon", ("red_moon", "blue_moon", "green_star")) == {"red moon", "red block"}
    # moon is unique here but there are two reds.
    assert names_drawn("red_moon", ("red_moon", "red_pentagon", "green_star")) == {"red moon", "moon"}


def test_bad_block_name_is_rejected_with_the_valid_words():
    with pytest.raises(ValueError, match=r"purple_moon.*colour in"):
        tasks.describe_block("purple_moon", FOUR_BLOCKS, np.random.default_rng(0))


# --- wording --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("family", "pattern"),
    [
        ("block2block", rf"^{VERB} .+ (to|towards|close to|next to) the .+$"),
        ("block2pole", rf"^{VERB} .+ (to|towards|close to|next to) the purple pole$"),
        ("block2absolute", rf"^{VERB} .+ (to the|towards your|away from your) .+$"),
        ("block2blockrelative", rf"^{VERB} .+ (of|above|below) the .+$"),
        ("block2relative", rf"^{VERB} .+ (up|down|left|right|upwards|downwards)$"),
        ("separate", r"^(pull the .+ apart from|move the .+ away from|separate the .+ from) the .+$"),
    ],
)
def test_instructions_follow_the_family_pattern(family, pattern):
    rng = np.random.default_rng(1)
    for _ in range(30):
        goal = tasks.sample_goal(family, EIGHT_BLOCKS, random_layout(rng, EIGHT_BLOCKS, tasks.needs_pole(family)), rng)
        if goal is None:
            continue
        assert re.match(pattern, goal.instruction), goal.instruction
        colour, shape = goal.pushed.split("_")
        assert f"{colour} {shape}" in goal.instruction


def test_block2relative_says_slightly_exactly_for_the_near_form():
    positions = {"red_moon": xy(0.375, 0.0)}
    for seed in range(40):
        goal = tasks.sample_goal("block2relative", ("red_moon",), positions, np.random.default_rng(seed))
        moved = np.linalg.norm(goal.goal_xy - positions["red_moon"])
        says_near = any(f" {word} " in goal.instruction for word in tasks.RELATIVE_NEAR_WORDS)
        assert moved == pytest.approx(0.15 if says_near else 0.25)


# --- success per family ---------------------------------------------------------------------------


def test_block2block_success_is_centre_distance_below_threshold():
    start = {"red_moon": xy(0.3, -0.1), "blue_cube": xy(0.45, 0.1)}
    goal = sample_where("block2block", ("red_moon", "blue_cube"), start, lambda g: g.pushed == "red_moon")
    assert goal.reference == "blue_cube" and goal.threshold == 0.05
    assert not goal.is_success(start)
    assert goal.is_success({**start, "red_moon": xy(0.45, 0.055)})
    assert not goal.is_success({**start, "red_moon": xy(0.45, 0.045)})
    assert goal.distance({**start, "red_moon": xy(0.45, 0.045)}) == pytest.approx(0.055)


def test_success_threshold_override_applies_only_to_block_to_block_and_pole():
    start = {"red_moon": xy(0.3, 0.0), "blue_cube": xy(0.45, 0.0)}
    goal = tasks.sample_goal("block2block", ("red_moon", "blue_cube"), start, np.random.default_rng(0), 0.1)
    assert goal.threshold == 0.1
    moved = {**start, goal.pushed: start[goal.reference] + xy(0.0, 0.08)}
    assert goal.is_success(moved)
    absolute = tasks.sample_goal("block2absolute", ("red_moon",), start, np.random.default_rng(0), 0.5)
    assert absolute.threshold in (0.1, 0.115)


def test_block2pole_success_and_pole_required():
    start = {"red_moon": xy(0.3, 0.0), tasks.POLE: xy(0.45, 0.1)}
    goal = tasks.sample_goal("block2pole", ("red_moon",), start, np.random.default_rng(0))
    assert (goal.pushed, goal.reference) == ("red_moon", tasks.POLE)
    assert goal.is_success({**start, "red_moon": xy(0.45, 0.06)})
    assert not goal.is_success({**start, "red_moon": xy(0.45, 0.04)})
    with pytest.raises(ValueError, match="pole"):
        tasks.sample_goal("block2pole", ("red_moon",), {"red_moon": xy(0.3, 0.0)}, np.random.default_rng(0))


def test_block2absolute_uses_the_location_and_a_tighter_centre_threshold():
    start = {"red_moon": xy(0.3, 0.2)}
    corner = sample_where("block2absolute", ("red_moon",), start, lambda g: g.location == "bottom_left")
    assert re.search("bottom left|lower left", corner.instruction)
    assert corner.threshold == 0.115
    assert corner.is_success({"red_moon": xy(0.575 - 0.08, -0.3048 + 0.08)})  # 0.113 away
    assert not corner.is_success({"red_moon": xy(0.575 - 0.09, -0.3048 + 0.08)})  # 0.120 away
    centre = sample_where("block2absolute", ("red_moon",), start, lambda g: g.location == "center")
    assert centre.threshold == 0.1
    assert centre.is_success({"red_moon": xy(0.35, 0.095)})
    assert not centre.is_success({"red_moon": xy(0.35, 0.105)})


def test_block2blockrelative_segment_rule():
    start = {"red_moon": xy(0.3, 0.2), "blue_cube": xy(0.4, 0.1)}

    def left_of_blue(goal):
        return goal.pushed == "red_moon" and goal.direction == "left"

    goal = sample_where("block2blockrelative", ("red_moon", "blue_cube"), start, left_of_blue)
    assert "left of the" in goal.instruction or "left side of the" in goal.instruction
    np.testing.assert_allclose(goal.offset, [0.0, -0.08])
    blue = start["blue_cube"]
    for along, across, expected in [
        (0.5, 0.0, True),  # near end of the segment
        (1.1, 0.0, True),  # far end
        (0.8, 0.035, True),  # beside the segment, within 0.04
        (0.8, 0.045, False),  # beside the segment, too far
        (1.65, 0.0, False),  # 0.044 past the far end
        (-0.8, 0.0, False),  # on the wrong side
    ]:
        positions = {"blue_cube": blue, "red_moon": blue + along * goal.offset + xy(across, 0.0)}
        assert goal.is_success(positions) is expected, (along, across)


def test_block2blockrelative_fails_when_the_target_block_moved_too_far():
    start = {"red_moon": xy(0.3, 0.2), "blue_cube": xy(0.4, 0.1)}
    goal = sample_where(
        "block2blockrelative",
        ("red_moon", "blue_cube"),
        start,
        lambda g: g.pushed == "red_moon" and g.direction == "up",
    )
    for blue_motion, expected in [(0.03, True), (0.06, False)]:
        blue = start["blue_cube"] + xy(0.0, blue_motion)
        positions = {"blue_cube": blue, "red_moon": blue + 0.8 * goal.offset}
        assert goal.distance(positions) == pytest.approx(0.0)
        assert goal.is_success(positions) is expected


def test_block2relative_goal_is_start_plus_displacement():
    start = {"red_moon": xy(0.4, 0.0)}
    goal = sample_where(
        "block2relative",
        ("red_moon",),
        start,
        lambda g: g.direction == "left" and " a " not in g.instruction and "slightly" not in g.instruction,
    )
    np.testing.assert_allclose(goal.goal_xy, [0.4, -0.25])
    assert goal.is_success({"red_moon": xy(0.4 + 0.09, -0.25)})
    assert not goal.is_success({"red_moon": xy(0.4 + 0.11, -0.25)})
    assert not goal.is_success({"red_moon": xy(0.4, 0.25)})  # the other way


def test_separate_goal_lies_beyond_the_neighbours_centroid():
    start = {
        "red_moon": xy(0.35, 0.0),
        "blue_cube": xy(0.35, 0.05),
        "green_star": xy(0.40, 0.0),
        "yellow_star": xy(0.5, -0.2),
    }
    blocks = tuple(start)
    goal = sample_where("separate", blocks, start, lambda g: g.pushed == "red_moon")
    assert goal.reference in ("blue_cube", "green_star")  # the far yellow star is no neighbour
    centroid = xy(0.375, 0.025)
    expected = centroid + 0.1 * (start["red_moon"] - centroid) / np.linalg.norm(start["red_moon"] - centroid)
    np.testing.assert_allclose(goal.goal_xy, expected)
    assert goal.is_success({**start, "red_moon": expected + xy(0.02, 0.0)})
    assert not goal.is_success({**start, "red_moon": expected + xy(0.03, 0.0)})
    assert not goal.is_success(start)


def test_target_xy_is_a_success_point_in_every_family():
    rng = np.random.default_rng(3)
    for family in tasks.FAMILIES:
        checked = 0
        while checked < 25:
            layout = random_layout(rng, FOUR_BLOCKS, tasks.needs_pole(family))
            goal = tasks.sample_goal(family, FOUR_BLOCKS, layout, rng)
            if goal is None:
                continue
            assert not goal.is_success(layout), (family, goal.instruction)
            assert goal.is_success({**layout, goal.pushed: goal.target_xy(layout)}), (family, goal.instruction)
            checked += 1


# --- sampling edge cases and errors ---------------------------------------------------------------


def test_sample_goal_returns_none_when_the_goal_is_already_met():
    close_pair = {"red_moon": xy(0.35, 0.0), "blue_cube": xy(0.35, 0.04)}
    assert tasks.sample_goal("block2block", tuple(close_pair), close_pair, np.random.default_rng(0)) is None
    at_pole = {"red_moon": xy(0.35, 0.0), tasks.POLE: xy(0.35, 0.03)}
    assert tasks.sample_goal("block2pole", ("red_moon",), at_pole, np.random.default_rng(0)) is None
    # 0.08 apart: a block-to-block goal at 0.05, already met at 0.1.
    pair = {"red_moon": xy(0.35, 0.0), "blue_cube": xy(0.35, 0.08)}
    assert tasks.sample_goal("block2block", tuple(pair), pair, np.random.default_rng(0), 0.05) is not None
    assert tasks.sample_goal("block2block", tuple(pair), pair, np.random.default_rng(0), 0.1) is None


def test_separate_needs_a_neighbour():
    apart = {"red_moon": xy(0.3, -0.1), "blue_cube": xy(0.45, 0.1)}
    assert tasks.sample_goal("separate", tuple(apart), apart, np.random.default_rng(0)) is None


def test_sampling_is_deterministic_for_a_seed():
    layout = random_layout(np.random.default_rng(5), FOUR_BLOCKS, with_pole=False)
    first = tasks.sample_goal("block2blockrelative", FOUR_BLOCKS, layout, np.random.default_rng(7))
    again = tasks.sample_goal("block2blockrelative", FOUR_BLOCKS, layout, np.random.default_rng(7))
    assert (first.instruction, first.pushed, first.reference) == (again.instruction, again.pushed, again.reference)


def test_bad_family_lists_the_valid_ones():
    with pytest.raises(ValueError, match="block2block, block2pole, block2absolute, block2blockrelative"):
        tasks.sample_goal("stack", FOUR_BLOCKS, {}, np.random.default_rng(0))
    with pytest.raises(ValueError, match="separate"):
        tasks.needs_pole("block_to_block")


def test_bad_threshold_and_missing_positions_are_rejected():
    layout = {"red_moon": xy(0.3, 0.0), "blue_cube": xy(0.45, 0.0)}
    with pytest.raises(ValueError, match="success_threshold"):
        tasks.sample_goal("block2block", tuple(layout), layout, np.random.default_rng(0), -0.05)
    with pytest.raises(ValueError, match="green_star"):
        tasks.sample_goal("block2block", (*layout, "green_star"), layout, np.random.default_rng(0))
