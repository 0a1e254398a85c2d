"""Language-Table task families: goal sampling, instruction wording and success.

Pure numpy on purpose: a goal only needs the xy of every object, so the same code scores an
episode in the simulator, in a recorded dataset or in a hand-written test layout.

Board frame (metres): +x points away from the robot base ("down" on the board, "top" is small x),
+y points right. Every function takes `positions`, a dict mapping block name (and "pole" when the
family needs it) to an xy array.
"""

from dataclasses import dataclass

import numpy as np

from lerobot_slotwm.sim.blocks import POLE_NAME as POLE
from lerobot_slotwm.sim.blocks import block_colour, block_shape

FAMILIES = ("block2block", "block2pole", "block2absolute", "block2blockrelative", "block2relative", "separate")

WORKSPACE_MIN_XY = np.array([0.15, -0.3048])
WORKSPACE_MAX_XY = np.array([0.60, 0.3048])
# Blocks and the effector are placed at reset inside the workspace shrunk by this margin.
RESET_MARGIN = 0.08
RESET_MIN_XY = WORKSPACE_MIN_XY + RESET_MARGIN
RESET_MAX_XY = WORKSPACE_MAX_XY - RESET_MARGIN

PUSH_VERBS = ("push the", "move the", "slide the", "put the")
TOWARD_PREPOSITIONS = ("to the", "towards the", "close to the", "next to the")

# Success thresholds per family. Only block2block and block2pole accept an override (the paper scores
# block-to-block at 0.05, 0.075 and 0.1); the others are fixed by the original benchmark.
DEFAULT_THRESHOLDS = {
    "block2block": 0.05,
    "block2pole": 0.05,
    "block2absolute": 0.115,
    "block2blockrelative": 0.04,
    "block2relative": 0.1,
    "separate": 0.025,
}
OVERRIDABLE_THRESHOLD_FAMILIES = ("block2block", "block2pole")
ABSOLUTE_CENTER_THRESHOLD = 0.1
# A block-to-block (or pole) goal needs a pair that starts at least this far apart.
MIN_START_PAIR_DISTANCE = 0.06

# Absolute locations use the board's x range shifted by -0.025 (x from 0.125 to 0.575).
ABSOLUTE_LOCATIONS = {
    "top": np.array([0.125, 0.0]),
    "top_left": np.array([0.125, -0.3048]),
    "top_right": np.array([0.125, 0.3048]),
    "center": np.array([0.35, 0.0]),
    "center_left": np.array([0.35, -0.3048]),
    "center_right": np.array([0.35, 0.3048]),
    "bottom": np.array([0.575, 0.0]),
    "bottom_left": np.array([0.575, -0.3048]),
    "bottom_right": np.array([0.575, 0.3048]),
}
# Whole phrases after the block name: most read "to the <location>", a few carry their own preposition.
ABSOLUTE_LOCATION_PHRASES = {
    "top": ("to the top", "to the top side", "to the top of the board", "towards your base"),
    "top_left": (
        "to the top left",
        "to the top left corner",
        "to the upper left corner",
        "to the top left of the board",
    ),
    "top_right": (
        "to the top right",
        "to the top right corner",
        "to the upper right corner",
        "to the top right of the board",
    ),
    "center": ("to the center", "to the middle", "to the middle of the board", "to the center of the board"),
    "center_left": ("to the left side", "to the left side of the board", "to the center left", "to the middle left"),
    "center_right": (
        "to the right side",
        "to the right side of the board",
        "to the center right",
        "to the middle right",
    ),
    "bottom": ("to the bottom", "to the bottom side", "to the bottom of the board", "away from your base"),
    "bottom_left": (
        "to the bottom left",
        "to the bottom left corner",
        "to the lower left corner",
        "to the bottom left of the board",
    ),
    "bottom_right": (
        "to the bottom right",
        "to the bottom right corner",
        "to the lower right corner",
        "to the bottom right of the board",
    ),
}
# The oracle cannot bring a block all the way to a location on the board's edge (the pusher stops at the
# workspace bounds), so it aims at the location clipped into this box; every clipped point still succeeds.
ABSOLUTE_REACHABLE_MIN_XY = np.array([0.175, -0.27])
ABSOLUTE_REACHABLE_MAX_XY = np.array([0.575, 0.27])

# Unit-free direction signs: up = -x, down = +x, left = -y, right = +y.
DIRECTIONS = {
    "up": np.array([-1.0, 0.0]),
    "down": np.array([1.0, 0.0]),
    "left": np.array([0.0, -1.0]),
    "right": np.array([0.0, 1.0]),
    "up_left": np.array([-1.0, -1.0]),
    "up_right": np.array([-1.0, 1.0]),
    "down_left": np.array([1.0, -1.0]),
    "down_right": np.array([1.0, 1.0]),
}

# block2blockrelative: the goal offset from the target block is 0.08 along an axis, (0.04, 0.04) on a
# diagonal; the pushed block must end near the segment from 0.5x to 1.1x that offset.
BLOCK_RELATIVE_AXIS_OFFSET = 0.08
BLOCK_RELATIVE_DIAGONAL_OFFSET = 0.04
BLOCK_RELATIVE_SEGMENT = (0.5, 1.1)
BLOCK_RELATIVE_MAX_REFERENCE_MOTION = 0.05
# Keep the far end of the goal segment (where the oracle aims) this far inside the workspace, so the
# pusher can get behind the block there (it cannot come closer than about 0.173 to the robot base).
BLOCK_RELATIVE_TARGET_MARGIN = 0.04
BLOCK_RELATIVE_PHRASES = {
    "up": ("above the", "to the top of the", "on the top side of the"),
    "down": ("below the", "to the bottom of the", "on the bottom side of the"),
    "left": ("to the left of the", "left of the", "on the left side of the"),
    "right": ("to the right of the", "right of the", "on the right side of the"),
    "up_left": ("diagonally up and to the left of the", "to the top left of the", "diagonally above and left of the"),
    "up_right": (
        "diagonally up and to the right of the",
        "to the top right of the",
        "diagonally above and right of the",
    ),
    "down_left": (
        "diagonally down and to the left of the",
        "to the bottom left of the",
        "diagonally below and left of the",
    ),
    "down_right": (
        "diagonally down and to the right of the",
        "to the bottom right of the",
        "diagonally below and right of the",
    ),
}

# block2relative: move the block from its start by 0.15 ("slightly") or 0.25 along the direction.
RELATIVE_DISTANCES = {"near": 0.15, "far": 0.25}
RELATIVE_NEAR_WORDS = ("slightly", "a bit", "a little")
RELATIVE_PHRASES = {
    "up": ("up", "upwards"),
    "down": ("down", "downwards"),
    "left": ("left", "to the left"),
    "right": ("right", "to the right"),
    "up_left": ("up and to the left", "diagonally up and left"),
    "up_right": ("up and to the right", "diagonally up and right"),
    "down_left": ("down and to the left", "diagonally down and left"),
    "down_right": ("down and to the right", "diagonally down and right"),
}

# separate: blocks within this distance of the pushed block are its neighbours; the goal lies this far
# from their centroid, on the pushed block's side.
SEPARATE_NEIGHBOUR_RADIUS = 0.08
SEPARATE_GOAL_DISTANCE = 0.1
SEPARATE_TEMPLATES = (
    "pull the {pushed} apart from the {reference}",
    "move the {pushed} away from the {reference}",
    "separate the {pushed} from the {reference}",
)


@dataclass(frozen=True, eq=False)
class Goal:
    """One episode's task: which block goes where, how it is worded and how success is measured.

    `goal_xy` is the fixed goal point of block2absolute (the location), block2relative (start plus the
    displacement) and separate (computed at the start); `offset` is block2blockrelative's offset from
    the reference block. Goals compare by identity (they hold numpy arrays).
    """

    family: str
    instruction: str
    pushed: str
    reference: str | None
    start: dict[str, np.ndarray]
    threshold: float
    goal_xy: np.ndarray | None = None
    offset: np.ndarray | None = None
    location: str | None = None
    direction: str | None = None

    def target_xy(self, positions: dict[str, np.ndarray]) -> np.ndarray:
        """Where the pushed block should be brought now; a point that, once reached, means success."""
        if self.family in ("block2block", "block2pole"):
            reference = _xy(positions, self.reference)
            # Stop short of the reference on the pushed block's side: the blocks cannot overlap.
            away = _unit(_xy(positions, self.pushed) - reference, fallback=self.start[self.pushed] - reference)
            return reference + away * 0.5 * self.threshold
        if self.family == "block2blockrelative":
            # The segment's far end: nearer ends lie so close to the reference block (0.028 from it on a
            # diagonal) that the pushed block would brush it on the way in.
            return _xy(positions, self.reference) + BLOCK_RELATIVE_SEGMENT[1] * self.offset
        if self.family == "block2absolute":
            return np.clip(self.goal_xy, ABSOLUTE_REACHABLE_MIN_XY, ABSOLUTE_REACHABLE_MAX_XY)
        return self.goal_xy.copy()

    def distance(self, positions: dict[str, np.ndarray]) -> float:
        """The distance compared to `threshold` (metres)."""
        pushed = _xy(positions, self.pushed)
        if self.family in ("block2block", "block2pole"):
            return float(np.linalg.norm(pushed - _xy(positions, self.reference)))
        if self.family == "block2blockrelative":
            reference = _xy(positions, self.reference)
            near, far = BLOCK_RELATIVE_SEGMENT
            return _distance_to_segment(pushed, reference + near * self.offset, reference + far * self.offset)
        return float(np.linalg.norm(pushed - self.goal_xy))

    def is_success(self, positions: dict[str, np.ndarray]) -> bool:
        """`distance < threshold`; block2blockrelative also needs the reference block left (nearly) in place."""
        if self.distance(positions) >= self.threshold:
            return False
        if self.family == "block2blockrelative":
            moved = np.linalg.norm(_xy(positions, self.reference) - self.start[self.reference])
            return bool(moved < BLOCK_RELATIVE_MAX_REFERENCE_MOTION)
        return True


def needs_pole(family: str) -> bool:
    """Whether the scene must hold the purple pole for this family."""
    _check_family(family)
    return family == "block2pole"


def describe_block(name: str, blocks_on_table: tuple[str, ...], rng: np.random.Generator) -> str:
    """Name a block as people did in Language-Table.

    "red moon" is always allowed; "red block" only if no other block on the table is red, "moon" only
    if no other block is a moon. One allowed form is drawn at random.
    """
    colour, shape = block_colour(name), block_shape(name)
    others = [(block_colour(other), block_shape(other)) for other in blocks_on_table if other != name]
    forms = [f"{colour} {shape}"]
    if all(other_colour != colour for other_colour, _ in others):
        forms.append(f"{colour} block")
    if all(other_shape != shape for _, other_shape in others):
        forms.append(shape)
    return forms[rng.integers(len(forms))]


def sample_goal(
    family: str,
    blocks: tuple[str, ...],
    positions: dict[str, np.ndarray],
    rng: np.random.Generator,
    success_threshold: float | None = None,
) -> Goal | None:
    """Draw a goal of `family` for the objects at `positions`, or None if this layout cannot host one.

    None means every candidate goal is already met or lies off the board; the caller then resamples the
    layout. `success_threshold` overrides the default only for block2block and block2pole (the paper's
    0.05 / 0.075 / 0.1); the other families always use their benchmark thresholds.
    """
    _check_family(family)
    if not blocks:
        raise ValueError("blocks must name at least one block on the table")
    required = list(blocks) + ([POLE] if needs_pole(family) else [])
    missing = [name for name in required if name not in positions]
    if missing:
        raise ValueError(f"positions lack {missing}; it holds {sorted(positions)}")
    threshold = _threshold(family, success_threshold)
    start = {name: np.array(xy, dtype=np.float64)[:2] for name, xy in positions.items()}
    for xy in start.values():
        xy.setflags(write=False)
    sampler = _SAMPLERS[family]
    return sampler(tuple(blocks), start, rng, threshold)


def _sample_block2block(blocks, start, rng, threshold):
    min_distance = max(MIN_START_PAIR_DISTANCE, threshold)
    pairs = [(a, b) for a in blocks for b in blocks if a != b and _dist(start, a, b) >= min_distance]
    if not pairs:
        return None
    pushed, reference = pairs[rng.integers(len(pairs))]
    instruction = (
        f"{_pick(PUSH_VERBS, rng)} {describe_block(pushed, blocks, rng)} "
        f"{_pick(TOWARD_PREPOSITIONS, rng)} {describe_block(reference, blocks, rng)}"
    )
    return Goal("block2block", instruction, pushed, reference, start, threshold)


def _sample_block2pole(blocks, start, rng, threshold):
    min_distance = max(MIN_START_PAIR_DISTANCE, threshold)
    candidates = [block for block in blocks if _dist(start, block, POLE) >= min_distance]
    if not candidates:
        return None
    pushed = candidates[rng.integers(len(candidates))]
    instruction = (
        f"{_pick(PUSH_VERBS, rng)} {describe_block(pushed, blocks, rng)} {_pick(TOWARD_PREPOSITIONS, rng)} purple pole"
    )
    return Goal("block2pole", instruction, pushed, POLE, start, threshold)


def _sample_block2absolute(blocks, start, rng, threshold):
    candidates = []
    for block in blocks:
        for location, location_xy in ABSOLUTE_LOCATIONS.items():
            location_threshold = ABSOLUTE_CENTER_THRESHOLD if location == "center" else threshold
            if np.linalg.norm(start[block] - location_xy) >= location_threshold:
                candidates.append((block, location, location_threshold))
    if not candidates:
        return None
    pushed, location, location_threshold = candidates[rng.integers(len(candidates))]
    location_words = _pick(ABSOLUTE_LOCATION_PHRASES[location], rng)
    instruction = f"{_pick(PUSH_VERBS, rng)} {describe_block(pushed, blocks, rng)} {location_words}"
    goal_xy = ABSOLUTE_LOCATIONS[location].copy()
    return Goal(
        "block2absolute", instruction, pushed, None, start, location_threshold, goal_xy=goal_xy, location=location
    )


def _sample_block2blockrelative(blocks, start, rng, threshold):
    candidates = []
    for pushed in blocks:
        for reference in blocks:
            if pushed == reference:
                continue
            for direction in DIRECTIONS:
                offset = _block_relative_offset(direction)
                far_end = start[reference] + BLOCK_RELATIVE_SEGMENT[1] * offset
                if not _inside_workspace(far_end, BLOCK_RELATIVE_TARGET_MARGIN):
                    continue
                near, far = BLOCK_RELATIVE_SEGMENT
                segment = (start[reference] + near * offset, start[reference] + far * offset)
                if _distance_to_segment(start[pushed], *segment) >= threshold:
                    candidates.append((pushed, reference, direction, offset))
    if not candidates:
        return None
    pushed, reference, direction, offset = candidates[rng.integers(len(candidates))]
    instruction = (
        f"{_pick(PUSH_VERBS, rng)} {describe_block(pushed, blocks, rng)} "
        f"{_pick(BLOCK_RELATIVE_PHRASES[direction], rng)} {describe_block(reference, blocks, rng)}"
    )
    return Goal(
        "block2blockrelative", instruction, pushed, reference, start, threshold, offset=offset, direction=direction
    )


def _sample_block2relative(blocks, start, rng, threshold):
    candidates = []
    for block in blocks:
        for direction, signs in DIRECTIONS.items():
            for reach, distance in RELATIVE_DISTANCES.items():
                goal_xy = start[block] + distance * _unit(signs)
                if _inside_workspace(goal_xy, margin=0.0):
                    candidates.append((block, direction, reach, goal_xy))
    if not candidates:
        return None
    pushed, direction, reach, goal_xy = candidates[rng.integers(len(candidates))]
    direction_words = _pick(RELATIVE_PHRASES[direction], rng)
    if reach == "near":
        direction_words = f"{_pick(RELATIVE_NEAR_WORDS, rng)} {direction_words}"
    instruction = f"{_pick(PUSH_VERBS, rng)} {describe_block(pushed, blocks, rng)} {direction_words}"
    return Goal("block2relative", instruction, pushed, None, start, threshold, goal_xy=goal_xy, direction=direction)


def _sample_separate(blocks, start, rng, threshold):
    candidates = []
    for pushed in blocks:
        neighbours = [
            other for other in blocks if other != pushed and _dist(start, pushed, other) < SEPARATE_NEIGHBOUR_RADIUS
        ]
        if not neighbours:
            continue
        centroid = np.mean([start[other] for other in neighbours], axis=0)
        away = start[pushed] - centroid
        if np.linalg.norm(away) < 1e-6:
            continue
        goal_xy = centroid + SEPARATE_GOAL_DISTANCE * _unit(away)
        if not _inside_workspace(goal_xy, margin=0.0) or np.linalg.norm(start[pushed] - goal_xy) < threshold:
            continue
        candidates.extend((pushed, reference, goal_xy) for reference in neighbours)
    if not candidates:
        return None
    pushed, reference, goal_xy = candidates[rng.integers(len(candidates))]
    instruction = _pick(SEPARATE_TEMPLATES, rng).format(
        pushed=describe_block(pushed, blocks, rng), reference=describe_block(reference, blocks, rng)
    )
    return Goal("separate", instruction, pushed, reference, start, threshold, goal_xy=goal_xy)


_SAMPLERS = {
    "block2block": _sample_block2block,
    "block2pole": _sample_block2pole,
    "block2absolute": _sample_block2absolute,
    "block2blockrelative": _sample_block2blockrelative,
    "block2relative": _sample_block2relative,
    "separate": _sample_separate,
}


def _check_family(family: str) -> None:
    if family not in FAMILIES:
        raise ValueError(f"Unknown task family {family!r}; valid families: {', '.join(FAMILIES)}")


def _threshold(family: str, success_threshold: float | None) -> float:
    if success_threshold is None or family not in OVERRIDABLE_THRESHOLD_FAMILIES:
        return DEFAULT_THRESHOLDS[family]
    if not np.isfinite(success_threshold) or success_threshold <= 0:
        raise ValueError(f"success_threshold must be a positive number of metres, got {success_threshold!r}")
    return float(success_threshold)


def _block_relative_offset(direction: str) -> np.ndarray:
    signs = DIRECTIONS[direction]
    is_diagonal = np.count_nonzero(signs) == 2
    return signs * (BLOCK_RELATIVE_DIAGONAL_OFFSET if is_diagonal else BLOCK_RELATIVE_AXIS_OFFSET)


def _xy(positions: dict[str, np.ndarray], name: str) -> np.ndarray:
    if name not in positions:
        raise KeyError(f"positions lack {name!r}; it holds {sorted(positions)}")
    return np.asarray(positions[name], dtype=np.float64)[:2]


def _dist(positions: dict[str, np.ndarray], a: str, b: str) -> float:
    return float(np.linalg.norm(positions[a] - positions[b]))


def _unit(vector: np.ndarray, fallback: np.ndarray | None = None) -> np.ndarray:
    norm = np.linalg.norm(vector)
    if norm < 1e-9:
        return _unit(fallback) if fallback is not None else np.array([1.0, 0.0])
    return vector / norm


def _distance_to_segment(point: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    t = np.clip(np.dot(point - a, ab) / np.dot(ab, ab), 0.0, 1.0)
    return float(np.linalg.norm(point - (a + t * ab)))


def _inside_workspace(xy: np.ndarray, margin: float) -> bool:
    return bool(np.all(xy >= WORKSPACE_MIN_XY + margin) and np.all(xy <= WORKSPACE_MAX_XY - margin))


def _pick(options: tuple[str, ...], rng: np.random.Generator) -> str:
    return options[rng.integers(len(options))]
