"""`slotwm-quality savi`: how well a SAVi checkpoint's slots find the objects of held-out simulator scenes.

SAVi runs recurrently over each whole episode, as at inference and in `slotwm-data extract-slots`. Each pixel goes to
the slot whose decoder mask is largest there, and these slot segmentations are compared with the simulator's own,
rendered at SAVi's image size (so no resizing is needed):

- FG-ARI and mBO over the whole episode (a slot must keep its object over time) and per frame (averaged over the
  frames): a gap between the two means slots swap objects during the episode;
- PSNR and SSIM of the reconstructions against the frames;
- for a SAVi trained with a position read-out (`position_loss_weight` > 0), how far each conditioned slot's read-out
  is from its object's true location ((row, column) / image size, mean absolute error), overall and for each frame
  index: a slot that loses its object shows as an error that grows with time. Per object too (the blocks in
  block-set order, then the pusher), beside how far each object moves from its first-frame location: the error of a
  read-out that never moved, which a slot must beat to be tracking its object at all;
- for a SAVi with position tracking, the same errors of the tracked positions (the conditioned slots' attention
  centroids), as `tracking_error...`.

Writes metrics.json (per episode and the means over episodes), slots.png (a few frames of the first episode: frame,
reconstruction, true segmentation, slot segmentation and what each slot covers) and slots.gif (the same, every frame).
"""

import math
from pathlib import Path

import numpy as np
import torch
from torch import Tensor
from tqdm import tqdm

from lerobot_slotwm.nn.pixels import frames_from_uint8, from_savi_range, to_savi_range
from lerobot_slotwm.nn.savi import SAVi
from lerobot_slotwm.quality.checkpoints import conditioning, load_savi_from, read_stage_checkpoint, slot_objects
from lerobot_slotwm.quality.episodes import DEFAULT_HELD_OUT_SEED, HeldOutEpisode, render_episodes
from lerobot_slotwm.quality.metrics import fg_ari, mean_best_overlap, psnr, ssim
from lerobot_slotwm.quality.outputs import write_json
from lerobot_slotwm.quality.pictures import grid, image_tile, label_tile, masked_tile, save_gif, save_png

METRICS_FILE, GRID_FILE, VIDEO_FILE = "metrics.json", "slots.png", "slots.gif"
SCORES = ("fg_ari", "fg_ari_per_frame", "mbo", "mbo_per_frame", "psnr", "ssim")
FPS = 10  # the simulator's control rate


def savi_report(
    checkpoint: str,
    out_dir: Path,
    episodes: int = 10,
    seed: int = DEFAULT_HELD_OUT_SEED,
    task: str = "block2block",
    blocks: str = "4",
    num_frames: int = 100,
    picture_rows: int = 6,
    device: str = "cpu",
) -> dict:
    """Score the SAVi of any stage's checkpoint on `episodes` held-out episodes; write the report into `out_dir`."""
    for name, value in (("--episodes", episodes), ("--frames", num_frames), ("--picture-rows", picture_rows)):
        if value < 1:
            raise ValueError(f"{name} must be at least 1, got {value}")
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    config, state = read_stage_checkpoint(checkpoint)
    savi = load_savi_from(config, state, device)
    seeds = list(range(seed, seed + episodes))
    scenes = render_episodes(task, blocks, config.savi.image_size, seeds, num_frames)
    per_episode = []
    for episode in tqdm(scenes, total=episodes, desc="savi quality", unit="episode"):
        reconstruction, masks, read_out, tracked = run_savi(
            savi, episode.frames, episode.first_object_locations, device
        )
        order = slot_objects(savi, episode.frames[0], episode.first_object_locations)
        per_episode.append(score_episode(episode, reconstruction, masks, read_out, tracked, order))
        if len(per_episode) == 1:
            write_pictures(out_dir, episode, reconstruction, masks, picture_rows)
    metrics = {
        "command": "savi",
        "checkpoint": str(checkpoint),
        "stage": config.stage,
        "task": task,
        "blocks": blocks,
        "seeds": seeds,
        "frames_per_episode": num_frames,
        "image_size": config.savi.image_size,
        "num_slots": config.savi.num_slots,
        "foreground": "blocks, pole and arm (board and floor are background)",
        **{score: _mean([episode[score] for episode in per_episode]) for score in SCORES},
        "per_episode": per_episode,
    }
    for prefix in ("location_error", "tracking_error"):
        if prefix not in per_episode[0]:
            continue
        metrics[prefix] = _mean([episode[prefix] for episode in per_episode])
        for name in (f"{prefix}_by_frame", f"{prefix}_by_object", "still_error_by_object"):
            metrics[name] = [float(value) for value in np.mean([episode[name] for episode in per_episode], axis=0)]
    write_json(out_dir / METRICS_FILE, metrics)
    return metrics


@torch.no_grad()
def run_savi(
    savi: SAVi, frames: np.ndarray, first_object_locations: np.ndarray, device: str
) -> tuple[Tensor, Tensor, np.ndarray | None, np.ndarray | None]:
    """uint8 frames (T, H, W, 3) -> reconstructions (T, 3, H, W) in [0, 1], slot masks (T, K, H, W), on the CPU, and
    the conditioned slots' locations (T, num_conditioned_slots, 2) by the position read-out (for a SAVi that has one)
    and as tracked (for a SAVi with position tracking), else None.

    A conditioned SAVi starts from `first_object_locations` (num_blocks + 1, 2); an unconditional one ignores them."""
    first_frame = to_savi_range(frames_from_uint8(frames[0])).to(device)[None]
    state = savi.initial_state(1, conditioning(savi, first_object_locations, device), first_frame)
    has_read_out = bool(savi.config.position_loss_weight)
    reconstructions, masks, read_outs, tracked = [], [], [], []
    for frame in frames:
        image = to_savi_range(frames_from_uint8(frame)).to(device)
        slots, _, state = savi.step(image[None], state)
        reconstruction, frame_masks = savi.decode(slots)
        reconstructions.append(from_savi_range(reconstruction[0]).cpu())
        masks.append(frame_masks[0, :, 0].cpu())
        if has_read_out:
            read_outs.append(savi.read_locations(slots[0]).cpu().numpy())
        if state.positions is not None:
            tracked.append(state.positions[0].cpu().numpy())
    read_out = np.stack(read_outs) if has_read_out else None
    return torch.stack(reconstructions), torch.stack(masks), read_out, np.stack(tracked) if tracked else None


def score_episode(
    episode: HeldOutEpisode,
    reconstruction: Tensor,
    masks: Tensor,
    read_out: np.ndarray | None = None,
    tracked: np.ndarray | None = None,
    order: list[int] | None = None,
) -> dict:
    """FG-ARI, mBO, PSNR, SSIM of the slots' masks and drawing; with `read_out` or `tracked` (T, slots, 2) locations,
    their errors against the objects each slot started on (`order`: slot_objects; None: slot i is object i)."""
    slot_labels = masks.argmax(dim=1).numpy()
    true_labels = episode.labels
    foreground = true_labels > 0
    frames = frames_from_uint8(episode.frames)
    frame_pairs = list(zip(true_labels, slot_labels, foreground, strict=True))
    scores = {
        "seed": episode.seed,
        "instruction": episode.instruction,
        "fg_ari": fg_ari(true_labels, slot_labels, foreground),
        "fg_ari_per_frame": _mean([fg_ari(*pair) for pair in frame_pairs]),
        "mbo": mean_best_overlap(true_labels, slot_labels, foreground),
        "mbo_per_frame": _mean([mean_best_overlap(*pair) for pair in frame_pairs]),
        "psnr": float(psnr(reconstruction, frames).mean()),
        "ssim": float(ssim(reconstruction, frames).mean()),
    }
    for prefix, estimate in (("location_error", read_out), ("tracking_error", tracked)):
        if estimate is not None:
            objects = list(range(estimate.shape[1])) if order is None else order
            scores.update(location_scores(prefix, estimate, episode.object_locations[:, objects]))
    return scores


def location_scores(prefix: str, estimate: np.ndarray, true_locations: np.ndarray) -> dict:
    """Mean absolute error of (T, objects, 2) estimated locations: overall, by frame and by object, and what an
    estimate stuck at frame 0 would score by object (how far each object moves from where it started)."""
    error = np.abs(estimate - true_locations).mean(axis=2)  # (T, objects)
    still = np.abs(true_locations - true_locations[0]).mean(axis=2)
    return {
        prefix: float(error.mean()),
        f"{prefix}_by_frame": [float(value) for value in error.mean(axis=1)],
        f"{prefix}_by_object": [float(value) for value in error.mean(axis=0)],
        "still_error_by_object": [float(value) for value in still.mean(axis=0)],
    }


def write_pictures(out_dir: Path, episode: HeldOutEpisode, reconstruction: Tensor, masks: Tensor, rows: int) -> None:
    num_slots = masks.shape[1]
    titles = ["frame", "SAVi", "simulator", "slots", *[f"slot {k + 1}" for k in range(num_slots)]]

    def tiles(t: int) -> list[np.ndarray]:
        frame = episode.frames[t]
        return [
            frame,
            image_tile(reconstruction[t]),
            label_tile(episode.labels[t]),
            label_tile(masks[t].argmax(dim=0).numpy() + 1),  # + 1: black is the true background's colour
            *[masked_tile(frame, mask) for mask in masks[t]],
        ]

    num_frames = len(episode.frames)
    shown = np.unique(np.linspace(0, num_frames - 1, min(rows, num_frames)).round().astype(int))
    title = f"seed {episode.seed}: {episode.instruction}"
    picture = grid([tiles(t) for t in shown], titles, [f"t={t}" for t in shown], title=title)
    save_png(out_dir / GRID_FILE, picture)
    video = [grid([tiles(t)], titles, title=f"{title} (t={t})") for t in range(num_frames)]
    save_gif(out_dir / VIDEO_FILE, video, FPS)


def _mean(values: list[float]) -> float:
    """Mean of the defined values (NaN marks a frame without foreground); NaN when none is."""
    defined = [value for value in values if not math.isnan(value)]
    return float(np.mean(defined)) if defined else float("nan")
