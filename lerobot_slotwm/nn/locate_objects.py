"""Where the blocks and the pusher are in a frame, from its pixels and a picture of the empty scene alone.

A conditioned SAVi starts its first slots from the objects' positions. Google's recordings and a real robot have no
simulator to ask, so this finds them in the first frame itself: every pixel unlike the empty scene is foreground;
the coloured foreground pixels are clustered into the blocks (k-means over position and hue, so two touching blocks of
different colours stay apart and two of one colour far apart do too), the grey foreground is the arm, and the pusher
is the arm's lowest end (the arm reaches into Language-Table's camera image from its top edge).

The blocks of a video's first frame come out in order of hue (red, yellow, green, blue, magenta), so a slot keeps a
colour from episode to episode when the board's blocks have different colours, as in the 4-block sets; the pusher
comes last. In the video's later frames each block is found again by its first-frame hue, which gives SAVi a target
for every frame without simulator state. Positions are (row, column) of the pixel centres divided by the image's
(height, width), the convention of the simulator's `object_locations`; an object that is not found (covered by the
arm, off the board) is marked so and placed at the frame's centre. A block hidden in the first frame shifts the
blocks after it in hue order by one place in that video.
"""

import math
from dataclasses import dataclass

import torch
from torch import Tensor

# In [0, 1] RGB units: a pixel whose largest channel difference from the empty scene exceeds this is foreground...
FOREGROUND_DIFFERENCE = 0.1
# ... and coloured (a block) when its max - min over RGB exceeds this; the arm and the board are grey.
BLOCK_SATURATION = 0.25
# How much hue counts against position in the clustering: hue lies on a circle of this radius, positions in [0, 1].
HUE_WEIGHT = 0.3
# The pusher is the mean of the arm's pixels in this many lowest rows.
PUSHER_ROWS = 3
KMEANS_ITERATIONS = 20
# Clusters whose centres (position and hue) lie closer than this are one block that k-means split, as it does when
# fewer blocks are seen than asked for: they are merged, and the missing blocks are not found.
MERGE_DISTANCE = 0.06
# Hue is cut here (a fraction of the circle) for ordering, so that reds on both sides of 0 sort first.
HUE_CUT = -1 / 12
# A block in a later frame is the first frame's block of the nearest hue, if within this (a fraction of the circle).
HUE_MATCH = 1 / 12


def hue(rgb: Tensor) -> Tensor:
    """(..., 3) RGB in [0, 1] -> (...) hue in [0, 1) (0 red, 1/3 green, 2/3 blue); grey pixels get 0."""
    red, green, blue = rgb.unbind(-1)
    high, low = rgb.amax(-1), rgb.amin(-1)
    span = (high - low).clamp(min=1e-6)
    off_red = torch.where(high == green, (blue - red) / span + 2, (red - green) / span + 4)
    value = torch.where(high == red, ((green - blue) / span) % 6, off_red)
    return value / 6 % 1


@dataclass
class Located:
    """What `locate_objects` found in a batch of frames."""

    positions: Tensor  # (B, num_blocks + 1, 2): the blocks', then the pusher's; the frame's centre where not found
    found: Tensor  # (B, num_blocks + 1) bool
    hues: Tensor  # (B, num_blocks): each block's hue in [0, 1), NaN where not found


def locate_objects(frames: Tensor, background: Tensor, num_blocks: int, hues: Tensor | None = None) -> Located:
    """Frames (B, 3, H, W) and the empty scene (3, H, W), both in [-1, 1] as SAVi reads them -> the blocks and the
    pusher. Without `hues` the blocks come in order of hue (a video's first frame); with the (B, num_blocks) hues
    that a video's first frame gave, each block found goes to the place of the nearest hue (within HUE_MATCH), so a
    block keeps its place in every frame of the video even while another is hidden."""
    if frames.ndim != 4 or frames.shape[1] != 3 or tuple(background.shape) != tuple(frames.shape[1:]):
        raise ValueError(
            f"locate_objects needs frames (B, 3, H, W) and a background (3, H, W) of the same size, got "
            f"{tuple(frames.shape)} and {tuple(background.shape)}"
        )
    located = [
        _locate_in_frame(frame, background, num_blocks, None if hues is None else hues[b])
        for b, frame in enumerate(frames)
    ]
    return Located(*(torch.stack(parts).to(frames.device) for parts in zip(*located, strict=True)))


def _locate_in_frame(
    frame: Tensor, background: Tensor, num_blocks: int, reference_hues: Tensor | None
) -> tuple[Tensor, Tensor, Tensor]:
    height, width = frame.shape[-2:]
    rgb = ((frame.float() + 1) / 2).clamp(0, 1).permute(1, 2, 0)  # (H, W, 3) in [0, 1]
    empty = ((background.float() + 1) / 2).clamp(0, 1).permute(1, 2, 0)
    foreground = (rgb - empty).abs().amax(-1) > FOREGROUND_DIFFERENCE
    coloured = foreground & (rgb.amax(-1) - rgb.amin(-1) > BLOCK_SATURATION)
    positions = torch.full((num_blocks + 1, 2), 0.5)
    found = torch.zeros(num_blocks + 1, dtype=torch.bool)
    hues = torch.full((num_blocks,), math.nan)
    rows, columns = torch.nonzero(coloured, as_tuple=True)
    if len(rows):
        pixels = torch.stack([(rows + 0.5) / height, (columns + 0.5) / width], dim=1)
        angle = 2 * math.pi * hue(rgb[rows, columns])
        points = torch.cat([pixels, HUE_WEIGHT * torch.stack([angle.cos(), angle.sin()], dim=1)], dim=1)
        centres, assignment = _kmeans(points, num_blocks)
        clusters = [c for c in range(num_blocks) if (assignment == c).any()]
        cluster_hues = {}
        for cluster in clusters:  # the circular mean hue
            members = angle[assignment == cluster]
            cluster_hues[cluster] = float(torch.atan2(members.sin().mean(), members.cos().mean()) / (2 * math.pi) % 1)
        if reference_hues is None:
            places = sorted(clusters, key=lambda c: (cluster_hues[c] - HUE_CUT) % 1)
            matches = list(enumerate(places))
        else:
            matches = _match_hues(cluster_hues, reference_hues.tolist())
        for place, cluster in matches:
            positions[place], found[place], hues[place] = centres[cluster, :2], True, cluster_hues[cluster]
    arm_rows, arm_columns = torch.nonzero(foreground & ~coloured, as_tuple=True)
    if len(arm_rows):
        lowest = arm_rows >= arm_rows.max() - (PUSHER_ROWS - 1)
        positions[-1] = torch.stack([(arm_rows[lowest] + 0.5).float().mean() / height,
                                     (arm_columns[lowest] + 0.5).float().mean() / width])  # fmt: skip
        found[-1] = True
    return positions.to(frame.dtype), found, hues


def _match_hues(cluster_hues: dict[int, float], reference: list[float]) -> list[tuple[int, int]]:
    """(place, cluster) pairs, nearest circular hue first, each place and cluster once, none further than HUE_MATCH;
    a place without a reference hue (its block not found in the first frame) takes none."""
    pairs = sorted(
        (min(abs(h - r) % 1, 1 - abs(h - r) % 1), place, cluster)
        for cluster, h in cluster_hues.items()
        for place, r in enumerate(reference)
        if not math.isnan(r)
    )
    matches, used_places, used_clusters = [], set(), set()
    for distance, place, cluster in pairs:
        if distance <= HUE_MATCH and place not in used_places and cluster not in used_clusters:
            matches.append((place, cluster))
            used_places.add(place)
            used_clusters.add(cluster)
    return matches


def _kmeans(points: Tensor, k: int) -> tuple[Tensor, Tensor]:
    """(N, F) -> k centres (k, F), each point's cluster (N,). Deterministic: farthest-point start from the first
    point, so the same frame always gives the same blobs. A cluster that loses all its points keeps its centre; one
    closer than MERGE_DISTANCE to a larger one joins it and is left empty."""
    centres = [points[0]]
    for _ in range(k - 1):
        distance = torch.cdist(points, torch.stack(centres)).amin(dim=1)
        centres.append(points[distance.argmax()])
    centres = torch.stack(centres)
    for _ in range(KMEANS_ITERATIONS):
        assignment = torch.cdist(points, centres).argmin(dim=1)
        counts = torch.bincount(assignment, minlength=k).to(points.dtype)
        sums = torch.zeros_like(centres).index_add_(0, assignment, points)
        centres = torch.where(counts[:, None] > 0, sums / counts.clamp(min=1)[:, None], centres)
    assignment = torch.cdist(points, centres).argmin(dim=1)
    counts = torch.bincount(assignment, minlength=k)
    kept: list[int] = []
    for cluster in torch.argsort(counts, descending=True, stable=True).tolist():
        near = [other for other in kept if torch.dist(centres[cluster], centres[other]) < MERGE_DISTANCE]
        if near:
            assignment[assignment == cluster] = near[0]
        else:
            kept.append(cluster)
    for cluster in kept:
        if (assignment == cluster).any():
            centres[cluster] = points[assignment == cluster].mean(dim=0)
    return centres, assignment
