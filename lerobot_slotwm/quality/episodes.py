"""Held-out episodes rendered fresh in the simulator: frames, the instruction and the true object segmentation.

The scripted oracle pushes, as in `slotwm-data collect`, but from seeds far from collect's (default 100000 onwards,
collect starts at 0), so the scored scenes were never trained on. Every episode has exactly the asked number of
frames: one that succeeds early holds still (the oracle stops pushing) until then, so that windows of a fixed length
always fit.

Each episode also carries a counterfactual goal: another instruction of its task family for the same scene, pushing
another block, which the world-model report rolls out next to the true one to see whether imagination follows the words.
"""

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from lerobot_slotwm.sim.env import LanguageTableEnv
from lerobot_slotwm.sim.oracle import ScriptedOracle
from lerobot_slotwm.sim.scene import BACKGROUND, BOARD, FLOOR
from lerobot_slotwm.sim.tasks import Goal, sample_goal

DEFAULT_HELD_OUT_SEED = 100_000
# What is not an object for the segmentation scores (see metrics.py): the board, the floor and empty sky.
BACKGROUND_NAMES = frozenset({BACKGROUND, BOARD, FLOOR})
# Goals drawn for the same scene while looking for a counterfactual (a draw is cheap numpy): enough that a block the
# scene lets be pushed is all but never missed.
COUNTERFACTUAL_DRAWS = 200


@dataclass
class HeldOutEpisode:
    seed: int
    instruction: str
    frames: np.ndarray  # (T, H, W, 3) uint8
    # (T, H, W) int64: 0 for background, i + 1 for object_names[i]; None when not asked for.
    labels: np.ndarray | None
    object_names: tuple[str, ...]
    # (T, num_blocks + 1, 2) float32: where the blocks and the pusher are in each frame (env.object_locations()).
    object_locations: np.ndarray
    # The blocks in object_locations' (and a conditioned SAVi's slots') order.
    block_names: tuple[str, ...] = ()
    goal: Goal | None = None
    # Another goal for the same scene (see counterfactual_goal); None where the scene hosts none.
    counterfactual: Goal | None = None
    # (N, H, W, 3) uint8: the same scene's first N frames with the oracle pushing for the counterfactual goal, what
    # the other words really change; None when not asked for, or where that reset did not give the same first frame.
    counterfactual_frames: np.ndarray | None = None

    @property
    def first_object_locations(self) -> np.ndarray:
        """(num_blocks + 1, 2): what a conditioned SAVi starts from."""
        return self.object_locations[0]


class ObjectLabeller:
    """Turns the simulator's body ids into one label per object: 0 for background, 1.. for the foreground objects.

    The arm is two bodies (robot and pusher) but one object, so labels go by name, not by body id.
    """

    def __init__(self, names_by_id: dict[int, str]):
        self.object_names = tuple(dict.fromkeys(n for n in names_by_id.values() if n not in BACKGROUND_NAMES))
        label_of_name = {name: index + 1 for index, name in enumerate(self.object_names)}
        self._lowest_id = min(names_by_id)
        self._label_of_id = np.zeros(max(names_by_id) - self._lowest_id + 1, dtype=np.int64)
        for body_id, name in names_by_id.items():
            self._label_of_id[body_id - self._lowest_id] = label_of_name.get(name, 0)

    def __call__(self, body_ids: np.ndarray) -> np.ndarray:
        return self._label_of_id[body_ids - self._lowest_id]


def render_episodes(
    task: str,
    blocks: str,
    image_size: int,
    seeds: list[int],
    num_frames: int,
    with_labels: bool = True,
    counterfactual_frames: int = 0,
) -> Iterator[HeldOutEpisode]:
    """One oracle episode of `num_frames` square frames per seed, rendered at `image_size` (as SAVi sees them), and
    with `counterfactual_frames` > 0 that many frames of the same scene under its counterfactual goal."""
    if num_frames < 1:
        raise ValueError(f"An episode needs at least 1 frame, got num_frames={num_frames}")
    env = LanguageTableEnv(
        task=task, blocks=blocks, render_height=image_size, render_width=image_size, max_episode_steps=num_frames
    )
    oracle = ScriptedOracle(env)
    try:
        for seed in seeds:
            episode = _render_episode(env, oracle, seed, num_frames, with_labels)
            if episode.counterfactual is not None and counterfactual_frames:
                frames = _oracle_frames(env, oracle, seed, counterfactual_frames, episode.counterfactual)
                if np.array_equal(frames[0], episode.frames[0]):
                    episode.counterfactual_frames = frames
            yield episode
    finally:
        env.close()


def _oracle_observations(env, oracle, seed: int, num_frames: int, goal: Goal | None = None) -> Iterator[dict]:
    """The `num_frames` observations of seed's scene with the oracle pushing (for `goal`, else the seed's own goal),
    one env step between them; while the caller holds one, the env is in that frame's state."""
    observation, _ = env.reset(seed=seed, options=None if goal is None else {"goal": goal})
    oracle.reset()
    for t in range(num_frames):
        yield observation
        if t + 1 < num_frames:
            observation, *_ = env.step(oracle.act())


def _render_episode(env, oracle, seed: int, num_frames: int, with_labels: bool) -> HeldOutEpisode:
    labeller = None
    frames, labels, object_locations = [], [], []
    for observation in _oracle_observations(env, oracle, seed, num_frames):
        frames.append(np.array(observation["rgb"], dtype=np.uint8))
        object_locations.append(observation["object_locations"])
        if with_labels:
            body_ids, names_by_id = env.segmentation()
            labeller = labeller or ObjectLabeller(names_by_id)
            labels.append(labeller(body_ids))
    block_names = tuple(env.scene.block_names)
    return HeldOutEpisode(
        seed=seed,
        instruction=env.task_description,
        frames=np.stack(frames),
        labels=np.stack(labels) if with_labels else None,
        object_names=labeller.object_names if labeller else (),
        object_locations=np.stack(object_locations).astype(np.float32),
        block_names=block_names,
        goal=env.goal,
        counterfactual=counterfactual_goal(env.goal, block_names, seed, env.success_threshold),
    )


def _oracle_frames(env, oracle, seed: int, num_frames: int, goal: Goal) -> np.ndarray:
    """The first frames of seed's scene with the oracle pushing for `goal` (the reset places the seed's layout again;
    the caller checks that it did)."""
    return np.stack(
        [np.array(o["rgb"], dtype=np.uint8) for o in _oracle_observations(env, oracle, seed, num_frames, goal)]
    )


def counterfactual_goal(
    goal: Goal, blocks: tuple[str, ...], seed: int, success_threshold: float | None = None
) -> Goal | None:
    """A goal of `goal`'s family for the same scene (its start positions) that pushes another block, naming as few of
    `goal`'s blocks as the scene allows (none where it can); None where no other block can be pushed.

    Drawn by the simulator's own task code, so it is worded as the family's instructions are and is not met at the
    start; `seed` makes the draw the same every run.
    """
    named = named_blocks(goal, blocks)
    rng = np.random.default_rng(seed)
    best, best_shared = None, len(named) + 1
    for _ in range(COUNTERFACTUAL_DRAWS):
        candidate = sample_goal(goal.family, blocks, goal.start, rng, success_threshold)
        if candidate is None or candidate.pushed == goal.pushed:
            continue
        shared = len(named_blocks(candidate, blocks) & named)
        if shared < best_shared:
            best, best_shared = candidate, shared
            if shared == 0:
                break
    return best


def named_blocks(goal: Goal, blocks: tuple[str, ...]) -> set[str]:
    """The blocks a goal's instruction names: the pushed one and a reference block (not the pole, not a location)."""
    return {name for name in (goal.pushed, goal.reference) if name in blocks}
