"""The scripted oracle solves seeded episodes of every family with small, bounded actions."""

import itertools

import numpy as np
import pytest

from lerobot_slotwm.sim import tasks
from lerobot_slotwm.sim.env import LanguageTableEnv
from lerobot_slotwm.sim.oracle import MAX_STEP, ScriptedOracle, _shortest_path, measure_oracle

MAX_STEPS = 200


def make_env(task, blocks="4"):
    # The oracle never looks at the camera: a tiny image keeps the test fast.
    return LanguageTableEnv(task=task, blocks=blocks, render_height=18, render_width=32)


def run_oracle(env, oracle, on_step=None):
    """Step the oracle until the episode ends -> (success, steps)."""
    oracle.reset()
    for step in range(1, MAX_STEPS + 1):
        action = oracle.act()
        assert action.shape == (2,) and action.dtype == np.float32
        assert np.all(np.isfinite(action)) and np.linalg.norm(action) <= MAX_STEP + 1e-6
        _, _, terminated, truncated, info = env.step(action)
        if on_step is not None:
            on_step()
        if terminated or truncated:
            return info["is_success"], step
    return False, MAX_STEPS


@pytest.mark.parametrize(
    ("task", "blocks"),
    [(family, "4") for family in tasks.FAMILIES] + [("block2block", "8"), ("block2blockrelative", "8")],
)
def test_oracle_solves_most_seeded_episodes(task, blocks):
    results = measure_oracle(task, blocks, episodes=3, seed=0)
    assert len(results) == 3
    successes = [steps for success, steps in results if success]
    assert len(successes) >= 2, f"{task} with {blocks} blocks: {results}"
    assert all(steps < MAX_STEPS for steps in successes)


def test_oracle_actions_are_small_float32_deltas():
    env = make_env("block2block")
    env.reset(seed=1)
    success, _ = run_oracle(env, ScriptedOracle(env))
    env.close()
    assert success


def test_oracle_pushes_around_the_reference_block_it_must_not_move():
    # The red moon starts right of the blue cube and must end left of it: the straight push would
    # shove the cube away (failing block2blockrelative's "reference stays put" rule).
    layout = {
        "blue_cube": (0.375, 0.0, 0.0),
        "red_moon": (0.375, 0.12, 0.0),
        "green_star": (0.25, -0.22, 0.0),
        "yellow_pentagon": (0.52, -0.22, 0.0),
        "effector": (0.5, 0.2),
    }
    start = {name: np.array(pose[:2]) for name, pose in layout.items() if name != "effector"}
    goal = tasks.Goal(
        family="block2blockrelative",
        instruction="push the red moon to the left of the blue cube",
        pushed="red_moon",
        reference="blue_cube",
        start=start,
        threshold=tasks.DEFAULT_THRESHOLDS["block2blockrelative"],
        offset=np.array([0.0, -tasks.BLOCK_RELATIVE_AXIS_OFFSET]),
        direction="left",
    )
    env = make_env("block2blockrelative")
    env.reset(seed=0, options={"layout": layout, "goal": goal})
    cube_start = env.object_positions()["blue_cube"].copy()
    largest_cube_motion = [0.0]

    def track_cube():
        motion = np.linalg.norm(env.object_positions()["blue_cube"] - cube_start)
        largest_cube_motion[0] = max(largest_cube_motion[0], motion)

    success, _ = run_oracle(env, ScriptedOracle(env), on_step=track_cube)
    env.close()
    assert success
    assert largest_cube_motion[0] < 0.02


def test_planned_path_goes_around_a_circle_in_the_way():
    centres, radii = np.array([[0.35, 0.0]]), np.array([0.05])
    start, goal = np.array([0.35, -0.1]), np.array([0.35, 0.1])
    path = _shortest_path(start, goal, centres, radii, tasks.WORKSPACE_MIN_XY, tasks.WORKSPACE_MAX_XY)
    np.testing.assert_allclose(path[-1], goal)
    points = np.array([start, *path])
    for a, b in itertools.pairwise(points):
        t = np.clip(np.dot(centres[0] - a, b - a) / np.dot(b - a, b - a), 0, 1)
        assert np.linalg.norm(a + t * (b - a) - centres[0]) >= 0.05 - 1e-9
    length = np.sum(np.linalg.norm(np.diff(points, axis=0), axis=1))
    assert length < 0.2 * 1.35  # a detour hugging the circle, not a wide loop
    free = _shortest_path(start, np.array([0.45, -0.1]), centres, radii, tasks.WORKSPACE_MIN_XY, tasks.WORKSPACE_MAX_XY)
    assert len(free) == 1  # nothing in the way: straight there


def test_bad_arguments_are_rejected():
    with pytest.raises(ValueError, match="max_step"):
        ScriptedOracle(env=None, max_step=0.5)
    with pytest.raises(ValueError, match="episodes"):
        measure_oracle("block2block", "4", episodes=0)
    with pytest.raises(ValueError, match="block2block, block2pole"):
        measure_oracle("stack", "4", episodes=1)
