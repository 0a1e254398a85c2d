"""Held-out episodes rendered fresh in the simulator: frames, the instruction and the true object segmentation.

The scripted oracle pushes, as in `slotwm-data collect`, but from seeds far from collect's (default 100000 onwards,
collect starts at 0), so the scored scenes were never trained on. Every episode has exactly the asked number of
frames: one that succeeds early holds still (the oracle stops pushing) until then, so that windows of a fixed length
always fit.
"""

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from lerobot_slotwm.sim.env import LanguageTableEnv
from lerobot_slotwm.sim.oracle import ScriptedOracle
from lerobot_slotwm.sim.scene import BACKGROUND, BOARD, FLOOR

DEFAULT_HELD_OUT_SEED = 100_000
# What is not an object for the segmentation scores (see metrics.py): the board, the floor and empty sky.
BACKGROUND_NAMES = frozenset({BACKGROUND, BOARD, FLOOR})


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
) -> Iterator[HeldOutEpisode]:
    """One oracle episode of `num_frames` square frames per seed, rendered at `image_size` (as SAVi sees them)."""
    if num_frames < 1:
        raise ValueError(f"An episode needs at least 1 frame, got num_frames={num_frames}")
    env = LanguageTableEnv(
        task=task, blocks=blocks, render_height=image_size, render_width=image_size, max_episode_steps=num_frames
    )
    oracle = ScriptedOracle(env)
    try:
        for seed in seeds:
            yield _render_episode(env, oracle, seed, num_frames, with_labels)
    finally:
        env.close()


def _render_episode(env, oracle, seed: int, num_frames: int, with_labels: bool) -> HeldOutEpisode:
    observation, _ = env.reset(seed=seed)
    oracle.reset()
    labeller = None
    frames, labels, object_locations = [], [], []
    for t in range(num_frames):
        frames.append(np.array(observation["rgb"], dtype=np.uint8))
        object_locations.append(observation["object_locations"])
        if with_labels:
            body_ids, names_by_id = env.segmentation()
            labeller = labeller or ObjectLabeller(names_by_id)
            labels.append(labeller(body_ids))
        if t + 1 < num_frames:
            observation, *_ = env.step(oracle.act())
    return HeldOutEpisode(
        seed=seed,
        instruction=env.task_description,
        frames=np.stack(frames),
        labels=np.stack(labels) if with_labels else None,
        object_names=labeller.object_names if labeller else (),
        object_locations=np.stack(object_locations).astype(np.float32),
    )
