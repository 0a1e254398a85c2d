"""The Language-Table gymnasium env: our PyBullet scene, a task family and the original's semantics.

An action is a 2-D delta added to the previous effector *target* (not to the measured effector
position); the target is clipped to the workspace and the arm follows it under position control
for one 10 Hz step. The episode succeeds (reward 100, terminated) when the task's goal is met and
is truncated after `max_episode_steps` steps.

Besides the original's observation keys, the env returns `pixels={"rgb": ...}` and `agent_pos`
(effector xy then target xy), the names LeRobot's `preprocess_observation` reads; `rgb` and
`pixels["rgb"]` are the same array, rendered once per step. `object_locations` is where each block, then the
pusher's tip, is in that image, (row, column) scaled to [0, 1]: a conditioned SAVi starts its slots from it.
"""

from typing import ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from lerobot_slotwm.sim import tasks
from lerobot_slotwm.sim.blocks import BLOCK_SETS
from lerobot_slotwm.sim.scene import LanguageTableScene, project_to_pixels

ACTION_LIMIT = 0.1
INSTRUCTION_LENGTH = 512
SUCCESS_REWARD = 100.0

# Reset, as in the original: the effector settles first, then the blocks are placed and settle.
EFFECTOR_SETTLE_SUBSTEPS = 100
OBJECT_SETTLE_SUBSTEPS = 200
MIN_OBJECT_DISTANCE = 0.0175  # between object centres (the original's rule; footprints may touch)
MIN_EFFECTOR_DISTANCE = 0.06  # between an object's centre and the effector
PLACEMENT_TRIES = 20  # per object, before the whole layout is drawn again
MAX_LAYOUT_ATTEMPTS = 200
MAX_GOAL_ATTEMPTS_ON_GIVEN_LAYOUT = 50
# Objects are released this far above their resting height so they never start inside the floor.
PLACEMENT_DROP = 0.002
# A settled layout is rejected when an object was knocked over or onto another one (overlapping
# placements, which the original's 0.0175 rule allows, can push blocks apart violently).
MAX_SETTLED_TILT = 0.1  # radians
MAX_SETTLED_HEIGHT_ERROR = 0.004  # metres above the resting height
EFFECTOR_TRANSLATION_MARGIN = 0.1  # the measured effector may lag or overshoot the clipped target
# `object_locations` lie in [0, 1] while an object is in the image. A block pushed off the board may leave it, but not
# by a whole image: the floor the camera sees (scene.VISIBLE_FLOOR_*) projects to rows -0.08..1.54, columns
# -0.79..1.79.
OBJECT_LOCATION_BOUNDS = (-1.0, 2.0)


class LanguageTableEnv(gym.Env):
    """Language-Table pushing tasks in PyBullet.

    Args:
        task: a task family, one of `tasks.FAMILIES`.
        blocks: a block set, one of `BLOCK_SETS` ("4", "4-unseen", "8").
        render_height, render_width: camera image size; the intrinsics scale with it.
        max_episode_steps: steps after which an episode is truncated.
        success_threshold: overrides the success distance of block2block and block2pole only.
        render_mode: "rgb_array" (`render()` returns the current observation's image) or None.
    """

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        task: str = "block2block",
        blocks: str = "4",
        render_height: int = 180,
        render_width: int = 320,
        max_episode_steps: int = 200,
        success_threshold: float | None = None,
        render_mode: str | None = "rgb_array",
    ):
        if task not in tasks.FAMILIES:
            raise ValueError(f"Unknown task {task!r}; valid tasks: {', '.join(tasks.FAMILIES)}")
        if blocks not in BLOCK_SETS:
            raise ValueError(f"Unknown block set {blocks!r}; valid block sets: {', '.join(BLOCK_SETS)}")
        for name, value in (("render_height", render_height), ("render_width", render_width)):
            if not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if not isinstance(max_episode_steps, (int, np.integer)) or max_episode_steps < 1:
            raise ValueError(f"max_episode_steps must be a positive integer, got {max_episode_steps!r}")
        if success_threshold is not None and not (np.isfinite(success_threshold) and success_threshold > 0):
            raise ValueError(
                f"success_threshold must be a positive number of metres or None, got {success_threshold!r}"
            )
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"Unknown render_mode {render_mode!r}; valid: {self.metadata['render_modes']} or None")

        self.task = task
        self.block_set = blocks
        self.render_height = int(render_height)
        self.render_width = int(render_width)
        self._max_episode_steps = int(max_episode_steps)
        self.success_threshold = success_threshold
        self.render_mode = render_mode

        self._scene = LanguageTableScene(BLOCK_SETS[blocks], with_pole=tasks.needs_pole(task))
        self._define_spaces()
        self.goal: tasks.Goal | None = None
        self._target_xy = np.asarray(self._scene.effector_position()[:2], dtype=np.float64)
        self._instruction_codes = np.zeros(INSTRUCTION_LENGTH, dtype=np.int32)
        self._rgb: np.ndarray | None = None
        self._elapsed_steps = 0

    def _define_spaces(self) -> None:
        low, high = tasks.WORKSPACE_MIN_XY.astype(np.float32), tasks.WORKSPACE_MAX_XY.astype(np.float32)
        image = spaces.Box(0, 255, (self.render_height, self.render_width, 3), dtype=np.uint8)
        margin = np.float32(EFFECTOR_TRANSLATION_MARGIN)
        self.observation_space = spaces.Dict(
            {
                "effector_translation": spaces.Box(low - margin, high + margin, dtype=np.float32),
                "effector_target_translation": spaces.Box(low, high, dtype=np.float32),
                "instruction": spaces.Box(0, 255, (INSTRUCTION_LENGTH,), dtype=np.int32),
                "rgb": image,
                "pixels": spaces.Dict({"rgb": image}),
                "object_locations": spaces.Box(
                    *OBJECT_LOCATION_BOUNDS, (len(BLOCK_SETS[self.block_set]) + 1, 2), dtype=np.float32
                ),
                "agent_pos": spaces.Box(
                    np.concatenate([low - margin, low]),
                    np.concatenate([high + margin, high]),
                    dtype=np.float32,
                ),
            }
        )
        self.action_space = spaces.Box(-ACTION_LIMIT, ACTION_LIMIT, (2,), dtype=np.float32)

    # ----- gymnasium API -----

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        # Only "layout" and "goal" mean something here; other callers' options (lerobot-eval passes its own) are
        # ignored.
        goal = options.get("goal")
        if goal is not None:
            self._check_goal(goal)
        if options.get("layout") is not None:
            self.goal = self._reset_to_layout(self._parse_layout(options["layout"]), goal)
        else:
            self.goal = self._reset_to_random_layout(goal)

        instruction = self.goal.instruction.encode("utf-8")
        if len(instruction) > INSTRUCTION_LENGTH:
            raise ValueError(
                f"The instruction is longer than {INSTRUCTION_LENGTH} UTF-8 bytes: {self.goal.instruction!r}"
            )
        self._instruction_codes = np.zeros(INSTRUCTION_LENGTH, dtype=np.int32)
        self._instruction_codes[: len(instruction)] = np.frombuffer(instruction, dtype=np.uint8)
        self._elapsed_steps = 0
        observation = self._observation()
        return observation, self._info()

    def step(self, action):
        if self.goal is None:
            raise RuntimeError("Call reset() before step().")
        delta = self._check_action(action)
        self._target_xy = np.clip(self._target_xy + delta, tasks.WORKSPACE_MIN_XY, tasks.WORKSPACE_MAX_XY)
        self._scene.drive_effector(self._target_xy)
        self._elapsed_steps += 1

        info = self._info()
        terminated = info["is_success"]
        truncated = self._elapsed_steps >= self._max_episode_steps
        reward = SUCCESS_REWARD if terminated else 0.0
        return self._observation(), reward, terminated, truncated, info

    def render(self):
        """The current observation's camera image (no second render)."""
        if self.render_mode is None:
            gym.logger.warn("render() was called with render_mode=None; returning None.")
            return None
        return self._rgb

    def close(self):
        if self._scene is not None:
            self._scene.close()
            self._scene = None

    # ----- state for the oracle, tests and LeRobot -----

    @property
    def task_description(self) -> str:
        """The current episode's instruction (lerobot-eval reads it at every step)."""
        return self.goal.instruction if self.goal is not None else ""

    def object_positions(self) -> dict[str, np.ndarray]:
        """xy of every object on the table: the blocks and, for block2pole, "pole"."""
        return {name: self._scene.object_pose(name)[0][:2] for name in self._scene.object_names}

    def block_poses(self) -> dict[str, tuple[float, float, float]]:
        """(x, y, yaw) of every block (the pole is not a block: see `object_positions`)."""
        poses = {}
        for name in self._scene.block_names:
            position, euler = self._scene.object_pose(name)
            poses[name] = (float(position[0]), float(position[1]), float(euler[2]))
        return poses

    def object_locations(self) -> np.ndarray:
        """(num_blocks + 1, 2) float32: each block's centre in block-set order, then the pusher's tip, in the camera
        image as (row, column) divided by the image's (height, width): the same at every render size."""
        blocks = [self._scene.object_pose(name)[0] for name in self._scene.block_names]
        centres = np.array([*blocks, self._scene.pusher_tip_position()])
        columns, rows = project_to_pixels(centres, self.render_height, self.render_width).T
        return np.stack([rows / self.render_height, columns / self.render_width], axis=1).astype(np.float32)

    def effector_xy(self) -> np.ndarray:
        return self._scene.effector_position()[:2]

    def effector_target_xy(self) -> np.ndarray:
        return self._target_xy.copy()

    def segmentation(self) -> tuple[np.ndarray, dict[int, str]]:
        """(id per pixel, int32 (H, W); id -> name) at the env's render size.

        Names: "background", "floor", "board", "arm" (arm and pusher), the block names and "pole".
        """
        mask = self._scene.segmentation(self.render_height, self.render_width)
        return mask, dict(self._scene.segmentation_names)

    @property
    def scene(self) -> LanguageTableScene:
        return self._scene

    # ----- reset helpers -----

    def _reset_to_random_layout(self, goal: tasks.Goal | None) -> tasks.Goal:
        for _ in range(MAX_LAYOUT_ATTEMPTS):
            effector_xy = self.np_random.uniform(tasks.RESET_MIN_XY, tasks.RESET_MAX_XY)
            poses = self._sample_object_poses(effector_xy)
            if poses is None:
                continue
            self._place(effector_xy, poses)
            if not self._objects_settled():
                continue
            episode_goal = (
                goal
                if goal is not None
                else tasks.sample_goal(
                    self.task,
                    self._scene.block_names,
                    self.object_positions(),
                    self.np_random,
                    self.success_threshold,
                )
            )
            if episode_goal is not None:
                return episode_goal
        raise RuntimeError(
            f"Could not sample a {self.task!r} layout with block set {self.block_set!r} in {MAX_LAYOUT_ATTEMPTS} "
            "attempts (objects kept overlapping the effector or each other, or no goal fitted the layout)."
        )

    def _reset_to_layout(self, layout: dict, goal: tasks.Goal | None) -> tasks.Goal:
        effector_xy = layout.pop("effector", None)
        if effector_xy is None:
            effector_xy = self.np_random.uniform(tasks.RESET_MIN_XY, tasks.RESET_MAX_XY)
        self._place(np.asarray(effector_xy[:2], dtype=np.float64), layout)
        if goal is not None:
            return goal
        positions = self.object_positions()
        for _ in range(MAX_GOAL_ATTEMPTS_ON_GIVEN_LAYOUT):
            sampled = tasks.sample_goal(
                self.task, self._scene.block_names, positions, self.np_random, self.success_threshold
            )
            if sampled is not None:
                return sampled
        raise RuntimeError(
            f"The given layout cannot host a {self.task!r} goal (tried {MAX_GOAL_ATTEMPTS_ON_GIVEN_LAYOUT} times); "
            "pass options['goal'] or another layout."
        )

    def _sample_object_poses(self, effector_xy: np.ndarray) -> dict[str, tuple[float, float, float]] | None:
        """The original's rejection sampling; None when an object found no free spot in its tries."""
        poses: dict[str, tuple[float, float, float]] = {}
        for name in self._scene.object_names:
            for _ in range(PLACEMENT_TRIES):
                xy = self.np_random.uniform(tasks.RESET_MIN_XY, tasks.RESET_MAX_XY)
                far_from_effector = np.linalg.norm(xy - effector_xy) > MIN_EFFECTOR_DISTANCE
                far_from_objects = all(
                    np.hypot(xy[0] - x, xy[1] - y) > MIN_OBJECT_DISTANCE for x, y, _ in poses.values()
                )
                if far_from_effector and far_from_objects:
                    break
            else:
                return None
            poses[name] = (float(xy[0]), float(xy[1]), float(self.np_random.uniform(0, 2 * np.pi)))
        return poses

    def _place(self, effector_xy: np.ndarray, poses: dict[str, tuple[float, float, float]]) -> None:
        """Fresh world, effector settled at `effector_xy`, then the objects placed and settled.

        The world is rebuilt (about 0.1 s), not restored with `restore_initial_state()`: Bullet keeps contact caches
        across restoreState, and a reused world then replayed 2 of 8 seeded oracle episodes differently from a new one.
        """
        self._scene.close()
        self._scene = LanguageTableScene(BLOCK_SETS[self.block_set], with_pole=tasks.needs_pole(self.task))
        self._target_xy = np.asarray(effector_xy, dtype=np.float64).copy()
        self._scene.teleport_effector(self._target_xy)
        self._scene.step_physics(EFFECTOR_SETTLE_SUBSTEPS)
        for name, (x, y, yaw) in poses.items():
            self._scene.place_object(name, x, y, yaw, drop=PLACEMENT_DROP)
        self._scene.step_physics(OBJECT_SETTLE_SUBSTEPS)

    def _objects_settled(self) -> bool:
        for name in self._scene.object_names:
            position, euler = self._scene.object_pose(name)
            tilted = max(abs(euler[0]), abs(euler[1])) > MAX_SETTLED_TILT
            lifted = position[2] - self._scene.rest_height(name) > MAX_SETTLED_HEIGHT_ERROR
            outside = np.any(position[:2] < tasks.WORKSPACE_MIN_XY) or np.any(position[:2] > tasks.WORKSPACE_MAX_XY)
            if tilted or lifted or outside:
                return False
        return True

    def _parse_layout(self, layout) -> dict:
        if not isinstance(layout, dict):
            raise TypeError(f"options['layout'] must be a dict of name -> (x, y, yaw), got {type(layout).__name__}")
        valid = set(self._scene.object_names) | {"effector"}
        unknown = sorted(set(layout) - valid)
        if unknown:
            raise ValueError(f"options['layout'] names unknown objects {unknown}; valid names: {sorted(valid)}")
        missing = sorted(set(self._scene.object_names) - set(layout))
        if missing:
            raise ValueError(f"options['layout'] lacks {missing}: every object on the table needs a pose")
        parsed = {}
        for name, pose in layout.items():
            values = np.asarray(pose, dtype=np.float64).reshape(-1)
            expected = (2,) if name == "effector" else (2, 3)
            if values.size not in expected or not np.all(np.isfinite(values)):
                raise ValueError(
                    f"options['layout'][{name!r}] must be {'(x, y)' if name == 'effector' else '(x, y) or (x, y, yaw)'}"
                    f" of finite numbers, got {pose!r}"
                )
            parsed[name] = (
                tuple(values) if name == "effector" else (values[0], values[1], values[2] if values.size == 3 else 0.0)
            )
        return parsed

    def _check_goal(self, goal) -> None:
        if not isinstance(goal, tasks.Goal):
            raise TypeError(f"options['goal'] must be a tasks.Goal, got {type(goal).__name__}")
        for name in (goal.pushed, goal.reference):
            if name is not None and name not in self._scene.object_names:
                raise ValueError(
                    f"options['goal'] refers to {name!r}, which is not on the table; "
                    f"objects: {list(self._scene.object_names)}"
                )

    # ----- step helpers -----

    def _check_action(self, action) -> np.ndarray:
        try:
            delta = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError) as error:
            raise ValueError(f"The action must be 2 numbers (dx, dy), got {action!r}") from error
        if delta.shape != (2,):
            raise ValueError(f"The action must have shape (2,) (dx, dy), got shape {delta.shape}")
        if not np.all(np.isfinite(delta)):
            raise ValueError(f"The action must be finite, got {delta.tolist()}")
        # Deltas beyond the declared action space are clipped to it, as a Box-bounded policy would be.
        return np.clip(delta, -ACTION_LIMIT, ACTION_LIMIT)

    def _observation(self) -> dict:
        self._rgb = self._scene.render(self.render_height, self.render_width)
        effector = self.effector_xy().astype(np.float32)
        target = self._target_xy.astype(np.float32)
        return {
            "effector_translation": effector,
            "effector_target_translation": target,
            "instruction": self._instruction_codes.copy(),
            "rgb": self._rgb,
            "pixels": {"rgb": self._rgb},
            "agent_pos": np.concatenate([effector, target]),
            "object_locations": self.object_locations(),
        }

    def _info(self) -> dict:
        positions = self.object_positions()
        return {
            "is_success": bool(self.goal.is_success(positions)),
            "goal_distance": float(self.goal.distance(positions)),
            "success_threshold": float(self.goal.threshold),
        }
