"""Where the blocks and the pusher are in a frame, from its pixels and a picture of the empty scene alone.

A conditioned SAVi starts its first slots from the objects' positions. Google's recordings and a real robot have no
simulator to ask, so this finds them in the first frame itself: every pixel unlike the empty scene is foreground;
the coloured foreground pixels are clustered into the blocks (k-means over position and hue, so two touching blocks of
different colours stay apart and two of one colour far apart do too), the grey foreground is the arm, and the pusher
is the arm's lowest end (the arm reaches into Language-Table's camera image from its top edge).

The blocks come out in order of hue (red, yellow, green, blue, magenta), so a slot keeps a colour from episode to
episode when the board's blocks have different colours, as in the 4-block sets; the pusher comes last. Positions are
(row, column) of the pixel centres divided by the image's (height, width), the convention of the simulator's
`object_locations`; an object that is not found (covered by the arm, off the board) gets the frame's centre.
"""

import math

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


def hue(rgb: Tensor) -> Tensor:
    """(..., 3) RGB in [0, 1] -> (...) hue in [0, 1) (0 red, 1/3 green, 2/3 blue); grey pixels get 0."""
    red, green, blue = rgb.unbind(-1)
    high, low = rgb.amax(-1), rgb.amin(-1)
    span = (high - low).clamp(min=1e-6)
    off_red = torch.where(high == green, (blue - red) / span + 2, (red - green) / span + 4)
    value = torch.where(high == red, ((green - blue) / span) % 6, off_red)
    return value / 6 % 1


def locate_objects(frames: Tensor, background: Tensor, num_blocks: int) -> Tensor:
    """Frames (B, 3, H, W) and the empty scene (3, H, W), both in [-1, 1] as SAVi reads them -> (B, num_blocks + 1, 2)
    positions: the blocks in order of hue, then the pusher."""
    if frames.ndim != 4 or frames.shape[1] != 3 or tuple(background.shape) != tuple(frames.shape[1:]):
        raise ValueError(
            f"locate_objects needs frames (B, 3, H, W) and a background (3, H, W) of the same size, got "
            f"{tuple(frames.shape)} and {tuple(background.shape)}"
        )
    return torch.stack([_locate_in_frame(frame, background, num_blocks) for frame in frames])


def _locate_in_frame(frame: Tensor, background: Tensor, num_blocks: int) -> Tensor:
    height, width = frame.shape[-2:]
    rgb = ((frame.float() + 1) / 2).clamp(0, 1).permute(1, 2, 0)  # (H, W, 3) in [0, 1]
    empty = ((background.float() + 1) / 2).clamp(0, 1).permute(1, 2, 0)
    foreground = (rgb - empty).abs().amax(-1) > FOREGROUND_DIFFERENCE
    coloured = foreground & (rgb.amax(-1) - rgb.amin(-1) > BLOCK_SATURATION)
    centre = frame.new_tensor([0.5, 0.5])
    rows, columns = torch.nonzero(coloured, as_tuple=True)
    if len(rows):
        positions = torch.stack([(rows + 0.5) / height, (columns + 0.5) / width], dim=1).to(frame.dtype)
        angle = 2 * math.pi * hue(rgb[rows, columns])
        points = torch.cat([positions, HUE_WEIGHT * torch.stack([angle.cos(), angle.sin()], dim=1)], dim=1)
        centres, assignment = _kmeans(points, num_blocks)
        keys, blocks = [], []
        for cluster in range(num_blocks):
            members = angle[assignment == cluster]
            if len(members):  # the circular mean hue, cut at HUE_CUT
                mean = torch.atan2(members.sin().mean(), members.cos().mean()) / (2 * math.pi)
                keys.append(float((mean - HUE_CUT) % 1))
                blocks.append(centres[cluster, :2])
            else:  # sorts last
                keys.append(math.inf)
                blocks.append(centre)
        blocks = torch.stack([blocks[i] for i in sorted(range(num_blocks), key=keys.__getitem__)])
    else:
        blocks = centre.expand(num_blocks, 2)
    arm = foreground & ~coloured
    arm_rows, arm_columns = torch.nonzero(arm, as_tuple=True)
    if len(arm_rows):
        lowest = arm_rows >= arm_rows.max() - (PUSHER_ROWS - 1)
        pusher = torch.stack([(arm_rows[lowest] + 0.5).float().mean() / height,
                              (arm_columns[lowest] + 0.5).float().mean() / width]).to(frame.dtype)  # fmt: skip
    else:
        pusher = centre
    return torch.cat([blocks, pusher[None]], dim=0)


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
