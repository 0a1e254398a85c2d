"""A scripted pusher for every Language-Table task family.

It plays the role of Google's oracle (which generated the 200k-episode oracle datasets) with a
simpler planner that is honest about its success rate (see benchmarks/oracle_success.py):

1. Plan the pushed block's path to the goal around the other objects (a visibility graph over
   circles around them) and push toward its first waypoint.
2. Bring the pusher through free space (same planner, objects as circles) to a pre-push point
   0.05 behind the block along the push direction (0.06 to 0.08 when that point is blocked).
3. Approach to 0.03 behind the block, then push along the push line while sliding back onto it
   when the block drifts; leave the push and realign when the pusher is no longer behind the
   block, and retry from further back when the block is stuck.
4. Slow down near the goal and the corners of the block's path so the block does not overshoot.

It reads the env only through `goal`, `object_positions()`, `effector_xy()` and
`effector_target_xy()`. `measure_oracle` runs it over seeded episodes and reports its success.
"""

import numpy as np

from lerobot_slotwm.sim.env import LanguageTableEnv
from lerobot_slotwm.sim.tasks import POLE, WORKSPACE_MAX_XY, WORKSPACE_MIN_XY

MAX_STEP = 0.03  # metres per 10 Hz step, about the speed of Google's oracle
SLOWDOWN_RADIUS = 0.1  # within this distance of the block's next waypoint (or goal) pushing slows down...
MIN_SPEED_FRACTION = 0.3  # ...to this fraction of MAX_STEP on arrival

PUSHER_RADIUS = 0.0127
BLOCK_RADIUS = 0.027  # a circle around any block footprint (the moon's half length is 0.026)
POLE_RADIUS = 0.006
FREE_SPACE_MARGIN = 0.008  # extra gap the pusher keeps from objects it must not touch
BLOCK_PATH_MARGIN = 0.02  # extra gap the pushed block keeps from other objects

PRE_PUSH_DISTANCES = (0.05, 0.06, 0.07, 0.08)  # behind the block centre, first choice first
# When no pre-push point is reachable (a block against the workspace edge), push along the nearest of
# these rotations of the wanted direction instead, e.g. along the edge first.
PUSH_ROTATIONS = tuple(np.deg2rad(angle) for angle in (0, 30, -30, 60, -60, 90, -90, 120, -120))
# Where the pusher can go: the workspace, except that the arm cannot bring it closer than about
# 0.173 to its base (measured in the scene: a target at x = 0.15, y = 0 leaves the effector at 0.173).
PUSHER_REACH_MIN_XY = np.array([0.18, WORKSPACE_MIN_XY[1] + 0.005])
PUSHER_REACH_MAX_XY = WORKSPACE_MAX_XY - 0.005
# The block's detours keep a pre-push distance inside that, so the pusher can get behind it from any side.
BLOCK_DETOUR_MIN_XY = PUSHER_REACH_MIN_XY + PRE_PUSH_DISTANCES[0]
BLOCK_DETOUR_MAX_XY = PUSHER_REACH_MAX_XY - PRE_PUSH_DISTANCES[0]
PRE_PUSH_TOLERANCE = 0.01  # the pusher is "at" the pre-push point within this distance
APPROACH_DISTANCE = 0.03  # from the pre-push point the pusher closes in to this distance behind the centre, then pushes
LATERAL_GAIN = 0.5  # each pushing step removes this fraction of the pusher's offset from the push line
PUSH_MAX_LATERAL = 0.02  # further off the push line than this, the pusher realigns
PUSH_MIN_BEHIND = 0.012  # the pusher must be at least this far behind the block centre...
PUSH_MAX_DISTANCE = 0.07  # ...and no further than this from it, else it has lost the block
STUCK_WINDOW = 8  # pushing steps over which the block must move at least...
STUCK_MIN_MOTION = 0.004  # ...this far, else the push is abandoned and retried from further back

RING_NODES = 12  # waypoints around each obstacle in the visibility graph
MEASURE_RENDER_SIZE = (18, 32)  # height, width: the oracle never looks at the camera


class ScriptedOracle:
    """Scripted pushing policy: `reset()` at every episode start, then `act()` once per step."""

    def __init__(self, env, max_step: float = MAX_STEP):
        if not 0 < max_step <= 0.1:
            raise ValueError(f"max_step must be in (0, 0.1] (the env's action bound), got {max_step}")
        self.env = env
        self.max_step = max_step
        self.reset()

    def reset(self) -> None:
        self._pushing = False
        self._push_history: list[np.ndarray] = []
        self._standoff_index = 0

    def act(self) -> np.ndarray:
        """The next action: a (2,) float32 delta for the effector target, at most `max_step` long."""
        goal = self.env.goal
        positions = {name: np.asarray(xy, dtype=np.float64)[:2] for name, xy in self.env.object_positions().items()}
        effector = np.asarray(self.env.effector_xy(), dtype=np.float64)[:2]
        block = positions[goal.pushed]
        if goal.is_success(positions):
            return np.zeros(2, dtype=np.float32)

        ignored = (goal.pushed, goal.reference) if goal.family in ("block2block", "block2pole") else (goal.pushed,)
        block_waypoint = self._block_waypoint(block, goal.target_xy(positions), positions, ignored)
        # Slow down before the goal and before every corner of the block's path: a kicked block slides on.
        to_waypoint = float(np.linalg.norm(block_waypoint - block))
        speed = self.max_step * float(np.clip(to_waypoint / SLOWDOWN_RADIUS, MIN_SPEED_FRACTION, 1.0))
        push_direction, pre_push = self._push_from(block, _unit(block_waypoint - block), positions, goal.pushed)

        if self._pushing and not self._keep_pushing(effector, block, push_direction):
            self._stop_pushing()
        if not self._pushing:
            if np.linalg.norm(effector - pre_push) <= PRE_PUSH_TOLERANCE:
                self._pushing = True
            else:
                centres, radii = self._pusher_obstacles(positions)
                path = _shortest_path(effector, pre_push, centres, radii, PUSHER_REACH_MIN_XY, PUSHER_REACH_MAX_XY)
                return self._action_toward(_walk(effector, path, self.max_step))

        self._push_history.append(block)
        return self._action_toward(effector + self._push_motion(effector, block, push_direction, speed))

    def _push_motion(self, effector, block, direction, speed) -> np.ndarray:
        """Advance along the push line, closing in fast while short of contact, and slide back onto the line.

        The block moves along the line from the pusher through its centre, so a pusher off the line
        pushes the block off it: the lateral offset is corrected at every step.
        """
        offset = effector - block
        normal = _normal(direction)
        behind = -float(np.dot(offset, direction))
        advance = speed + max(0.0, behind - APPROACH_DISTANCE)
        return advance * direction - LATERAL_GAIN * float(np.dot(offset, normal)) * normal

    def _keep_pushing(self, effector, block, direction) -> bool:
        """Whether the pusher is still behind the block and moving it; a stuck push retries from further back."""
        offset = effector - block
        behind = -float(np.dot(offset, direction))
        lateral = abs(float(np.dot(offset, _normal(direction))))
        if behind < PUSH_MIN_BEHIND or lateral > PUSH_MAX_LATERAL or np.linalg.norm(offset) > PUSH_MAX_DISTANCE:
            return False
        if len(self._push_history) >= STUCK_WINDOW:
            moved = np.linalg.norm(block - self._push_history[-STUCK_WINDOW])
            if moved < STUCK_MIN_MOTION:
                self._standoff_index = (self._standoff_index + 1) % len(PRE_PUSH_DISTANCES)
                return False
        return True

    def _stop_pushing(self) -> None:
        self._pushing = False
        self._push_history = []

    def _block_waypoint(self, block, final, positions, ignored) -> np.ndarray:
        """First point of the pushed block's path to `final` around the objects it should not hit."""
        names = [name for name in positions if name not in ignored]
        centres = np.array([positions[name] for name in names]).reshape(-1, 2)
        radii = np.array([_object_radius(name) + BLOCK_RADIUS + BLOCK_PATH_MARGIN for name in names])
        return _shortest_path(block, final, centres, radii, BLOCK_DETOUR_MIN_XY, BLOCK_DETOUR_MAX_XY)[0]

    def _push_from(self, block, direction, positions, pushed) -> tuple[np.ndarray, np.ndarray]:
        """(push direction, pre-push point): `direction` with the first free standoff behind the block.

        A standoff inside another object is taken when no free one is reachable (separate's blocks
        touch: the pusher then shoves through). Only when no standoff is reachable at all is the
        direction rotated.
        """
        others = [name for name in positions if name != pushed]
        distances = PRE_PUSH_DISTANCES[self._standoff_index :] + PRE_PUSH_DISTANCES[: self._standoff_index]
        for angle in PUSH_ROTATIONS:
            rotated = _rotate(direction, angle)
            reachable = [block - distance * rotated for distance in distances]
            reachable = [point for point in reachable if _inside(point, PUSHER_REACH_MIN_XY, PUSHER_REACH_MAX_XY)]
            for point in reachable:
                if all(
                    np.linalg.norm(point - positions[name]) > _object_radius(name) + PUSHER_RADIUS for name in others
                ):
                    return rotated, point
            if reachable:
                return rotated, reachable[0]
        return direction, np.clip(block - distances[0] * direction, PUSHER_REACH_MIN_XY, PUSHER_REACH_MAX_XY)

    def _pusher_obstacles(self, positions) -> tuple[np.ndarray, np.ndarray]:
        names = list(positions)
        centres = np.array([positions[name] for name in names]).reshape(-1, 2)
        radii = np.array([_object_radius(name) + PUSHER_RADIUS + FREE_SPACE_MARGIN for name in names])
        return centres, radii

    def _action_toward(self, point) -> np.ndarray:
        """The delta that moves the effector target to `point` (in the workspace), at most `max_step` long."""
        target = np.asarray(self.env.effector_target_xy(), dtype=np.float64)[:2]
        action = np.clip(point, WORKSPACE_MIN_XY, WORKSPACE_MAX_XY) - target
        norm = np.linalg.norm(action)
        if norm > self.max_step:
            action = action * (self.max_step / norm)
        return action.astype(np.float32)


def measure_oracle(
    family: str, blocks: str, episodes: int, seed: int = 0, max_steps: int = 200
) -> list[tuple[bool, int]]:
    """(success, steps taken) of the oracle in `episodes` episodes with seeds `seed`, `seed + 1`, ...

    The episodes run in this process, in one env; a seeded episode replays exactly, so a given call
    always gives the same answer.
    """
    for name, value in (("episodes", episodes), ("max_steps", max_steps)):
        if value < 1:
            raise ValueError(f"{name} must be at least 1, got {value}")
    env = LanguageTableEnv(
        task=family,
        blocks=blocks,
        render_height=MEASURE_RENDER_SIZE[0],
        render_width=MEASURE_RENDER_SIZE[1],
        max_episode_steps=max_steps,
    )
    oracle = ScriptedOracle(env)
    results = []
    try:
        for episode_seed in range(seed, seed + episodes):
            env.reset(seed=episode_seed)
            oracle.reset()
            steps, done = 0, False
            while not done:  # the env truncates at max_steps
                _, _, terminated, truncated, info = env.step(oracle.act())
                steps += 1
                done = terminated or truncated
            results.append((bool(info["is_success"]), steps))
    finally:
        env.close()
    return results


def _object_radius(name: str) -> float:
    return POLE_RADIUS if name == POLE else BLOCK_RADIUS


def _shortest_path(start, goal, centres, radii, min_xy, max_xy) -> list[np.ndarray]:
    """Shortest collision-free polyline from `start` to `goal` (without `start`) among circles.

    A visibility graph: nodes on a ring just outside every circle (and inside the box `min_xy`,
    `max_xy`), edges where a straight segment misses every circle, Dijkstra on top. Circles that
    hold `start` or `goal` shrink to leave them outside (the pusher may start touching a block, and
    a goal may lie next to one). When no path exists the straight segment is returned.
    """
    radii = np.minimum(radii, np.linalg.norm(centres - start, axis=1) - 1e-4)
    radii = np.minimum(radii, np.linalg.norm(centres - goal, axis=1) - 1e-4)
    keep = radii > 0
    centres, radii = centres[keep], radii[keep]
    if _segments_clear(start[None], goal[None], centres, radii)[0]:
        return [goal]

    angles = np.linspace(0.0, 2 * np.pi, RING_NODES, endpoint=False)
    ring = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    # Ring nodes far enough out that the chord between neighbours still misses the circle.
    ring_radius = radii / np.cos(np.pi / RING_NODES) + 1e-3
    ring_nodes = (centres[:, None, :] + ring_radius[:, None, None] * ring[None]).reshape(-1, 2)
    outside_all = np.all(np.linalg.norm(ring_nodes[:, None] - centres[None], axis=2) >= radii[None], axis=1)
    inside_box = np.all((ring_nodes >= min_xy) & (ring_nodes <= max_xy), axis=1)
    ring_nodes = ring_nodes[outside_all & inside_box]
    nodes = np.concatenate([start[None], ring_nodes, goal[None]])

    count = len(nodes)
    a = np.repeat(nodes, count, axis=0)
    b = np.tile(nodes, (count, 1))
    clear = _segments_clear(a, b, centres, radii).reshape(count, count)
    lengths = np.where(clear, np.linalg.norm(nodes[:, None] - nodes[None], axis=2), np.inf)
    previous = _dijkstra(lengths, source=0)
    if previous[count - 1] < 0:
        return [goal]
    path = [count - 1]
    while path[-1] != 0:
        path.append(previous[path[-1]])
    return [nodes[index] for index in reversed(path[:-1])]


def _walk(start: np.ndarray, path: list[np.ndarray], length: float) -> np.ndarray:
    """The point `length` along the polyline from `start` through `path` (its end if shorter)."""
    position = start
    for point in path:
        segment = np.linalg.norm(point - position)
        if segment >= length:
            return position + (point - position) * (length / segment)
        length -= segment
        position = point
    return position


def _segments_clear(a, b, centres, radii) -> np.ndarray:
    """For M segments a->b, whether each keeps outside every circle (M,)."""
    if len(centres) == 0:
        return np.ones(len(a), dtype=bool)
    ab = (b - a)[:, None, :]
    ac = centres[None] - a[:, None, :]
    squared = np.sum(ab * ab, axis=2)
    t = np.clip(np.sum(ac * ab, axis=2) / np.maximum(squared, 1e-12), 0.0, 1.0)
    closest = a[:, None, :] + t[..., None] * ab
    gaps = np.linalg.norm(closest - centres[None], axis=2)
    return np.all(gaps >= radii[None], axis=1)


def _dijkstra(lengths: np.ndarray, source: int) -> np.ndarray:
    """Predecessor of every node on its shortest path from `source` (-1 where unreachable)."""
    count = len(lengths)
    distance = np.full(count, np.inf)
    distance[source] = 0.0
    previous = np.full(count, -1)
    done = np.zeros(count, dtype=bool)
    for _ in range(count):
        current = int(np.argmin(np.where(done, np.inf, distance)))
        if not np.isfinite(distance[current]):
            break
        done[current] = True
        through = distance[current] + lengths[current]
        better = (through < distance) & ~done
        distance[better] = through[better]
        previous[better] = current
    return previous


def _unit(vector: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(vector)
    return vector / norm if norm > 1e-9 else np.array([1.0, 0.0])


def _normal(direction: np.ndarray) -> np.ndarray:
    return np.array([-direction[1], direction[0]])


def _rotate(vector: np.ndarray, angle: float) -> np.ndarray:
    cos, sin = np.cos(angle), np.sin(angle)
    return np.array([cos * vector[0] - sin * vector[1], sin * vector[0] + cos * vector[1]])


def _inside(xy: np.ndarray, min_xy: np.ndarray, max_xy: np.ndarray) -> bool:
    return bool(np.all(xy >= min_xy) and np.all(xy <= max_xy))
