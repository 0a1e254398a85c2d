"""`slotwm-quality world-model`: what the world model imagines, decoded to pixels and compared with what happens.

In each held-out episode SAVi encodes the frames recurrently from the episode's start. The slots of `history` frames
from `start_frame` on are the world model's input; it rolls out `steps` frames under the episode's instruction, and the
SAVi decoder turns the predicted slots, and SAVi's slots of the real future frames, into images. Per rollout step:

- prediction: PSNR and SSIM of the decoded prediction against the real future frame, and slot MSE against SAVi's
  slots of that frame (mean over slots and channels; training's `slot_loss` is slot_dim times this);
- savi_reconstruction: PSNR and SSIM of SAVi's own reconstruction of the real frame, the best a decoded
  prediction can reach;
- copy_last_frame: the same scores for "nothing moves" (the last history slots, decoded): a world model that has
  learnt anything beats it.

Writes metrics.json (per step, their means over the steps, and per episode), imagination.png (real / SAVi / imagined
rows for the first episodes) and imagination.gif (the history, then the rollout, real next to imagined).

metrics.json's "instruction_following" asks whether the imagination follows the words. The world model rolls out from
two starts, under the episode's instruction and under a counterfactual one (another instruction of the family for the
same scene, pushing another block: episodes.counterfactual_goal): the `static_start`, frame 0 repeated over the
history as the policy has it when an episode starts, and the `moving_start`, real frames from `moving_start_frame` on.
Per start: the slot error (slot MSE over the rollout) under each instruction and of copying the last slots; their
ratio true / counterfactual (1 for a model deaf to the instruction), with a 95 % bootstrap interval over the
episodes (`ratio_interval_95`: a few dozen episodes move it by a tenth); the instruction gain (counterfactual - true) /
copy; and the motion change, how far the two rollouts lie apart relative to how far the true one moves from the last
slots. Where slots have an identity (a conditioned SAVi: each block slot starts on one block, `slot_objects`) also
how often the block slot that each rollout moves most is the block that really moves most, and the block that
instruction names. From the static start the scene is also played by the oracle under the counterfactual goal, so
the words' real effect is known: `real_motion_change`, how far the real futures under the two instructions lie apart
relative to how far the true one moves, and `imagined_to_real_instruction_change`, the imagination's change over the
real one (1 for a model that reacts to the words as much as the world does).

FVD, the paper's video score, needs the weights of a Kinetics-400 I3D network. No installable package ships them
(`cd-fvd` downloads them on first use) and nothing may be downloaded at run time, so FVD is not computed.
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import Tensor
from tqdm import tqdm

from lerobot_slotwm.nn.lslotformer import LSlotFormer
from lerobot_slotwm.nn.pixels import frames_from_uint8, from_savi_range, to_savi_range
from lerobot_slotwm.nn.savi import SAVi
from lerobot_slotwm.nn.text_encoder import FrozenTextEncoder
from lerobot_slotwm.quality.checkpoints import (
    conditioning,
    load_savi_from,
    load_world_model_from,
    read_stage_checkpoint,
    slot_objects,
)
from lerobot_slotwm.quality.episodes import DEFAULT_HELD_OUT_SEED, HeldOutEpisode, render_episodes
from lerobot_slotwm.quality.metrics import psnr, ssim
from lerobot_slotwm.quality.outputs import write_json
from lerobot_slotwm.quality.pictures import grid, image_tile, save_gif, save_png

METRICS_FILE, GRID_FILE, VIDEO_FILE = "metrics.json", "imagination.png", "imagination.gif"
FPS = 10  # the simulator's control rate
SCORES = {
    "prediction": ("psnr", "ssim", "slot_mse"),
    "savi_reconstruction": ("psnr", "ssim"),
    "copy_last_frame": ("psnr", "ssim", "slot_mse"),
}
START_KINDS = ("static_start", "moving_start")
DEFAULT_MOVING_START_FRAME = 10  # the oracle's pusher reaches its block after about 7 to 17 frames
# A block that moves less than this (mean distance from its last seen place over the rollout, as a fraction of the
# image) has not really moved: in such a window no block is the one that moves most.
MIN_BLOCK_MOTION = 0.01


@dataclass
class Rollout:
    """One episode's imagined future next to the real one. Images (N, 3, H, W) in [0, 1], slots (N, K, D)."""

    seed: int
    instruction: str
    history_frames: Tensor
    history_reconstruction: Tensor
    real: Tensor
    reconstruction: Tensor
    predicted: Tensor
    copy_last: Tensor
    real_slots: Tensor
    predicted_slots: Tensor
    last_slots: Tensor


def imagination_report(
    checkpoint: str,
    out_dir: Path,
    episodes: int = 10,
    seed: int = DEFAULT_HELD_OUT_SEED,
    task: str = "block2block",
    blocks: str = "4",
    steps: int | None = None,
    start_frame: int = 0,
    text_encoder: str | None = None,
    picture_episodes: int = 3,
    device: str = "cpu",
    moving_start_frame: int = DEFAULT_MOVING_START_FRAME,
) -> dict:
    """Score the world model of a world_model or action_decoder checkpoint; write the report into `out_dir`.

    `steps` defaults to the rollout length the world model was trained for (the paper's 10).
    """
    for name, value in (("--episodes", episodes), ("--steps", steps), ("--picture-episodes", picture_episodes)):
        if value is not None and value < 1:
            raise ValueError(f"{name} must be at least 1, got {value}")
    for name, value in (("--start-frame", start_frame), ("--moving-start-frame", moving_start_frame)):
        if value < 0:
            raise ValueError(f"{name} must be >= 0, got {value}")
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    config, state = read_stage_checkpoint(checkpoint)
    world_model, encoder = load_world_model_from(checkpoint, config, state, text_encoder, device)
    savi = load_savi_from(config, state, device)
    history = config.world_model.history
    steps = config.world_model.rollout if steps is None else steps
    seeds = list(range(seed, seed + episodes))
    windows = {kind: start_window(kind, moving_start_frame, history, steps) for kind in START_KINDS}
    num_frames = max(start_frame + history + steps, *(future[-1] + 1 for _, future in windows.values()))
    static_future = windows["static_start"][1]
    scenes = render_episodes(
        task, blocks, config.savi.image_size, seeds, num_frames, with_labels=False,
        counterfactual_frames=static_future[-1] + 1,
    )  # fmt: skip
    per_episode, shown, following, without_counterfactual = [], [], {kind: [] for kind in START_KINDS}, []
    for episode in tqdm(scenes, total=episodes, desc="world model imagination", unit="episode"):
        frames, slots = encode_frames(savi, episode.frames, episode, device)
        rollout = imagine(savi, world_model, encoder, episode, frames, slots, start_frame, history, steps)
        per_episode.append(score_rollout(rollout))
        if len(shown) < picture_episodes:
            shown.append(rollout)
        if episode.counterfactual is None:
            without_counterfactual.append(episode.seed)
            continue
        order = slot_objects(savi, episode.frames[0], episode.first_object_locations)
        counterfactual_slots = None  # SAVi's slots of the real future under the other words, from the static start
        if episode.counterfactual_frames is not None:
            counterfactual_slots = encode_frames(savi, episode.counterfactual_frames, episode, device)[1]
        for kind, (past, future) in windows.items():
            real_counterfactual = counterfactual_slots[future] if kind == "static_start" else None
            following[kind].append(
                follow_instructions(world_model, encoder, episode, slots, past, future, order, real_counterfactual)
            )
    write_pictures(out_dir, shown)
    per_step = {
        group: {score: np.mean([episode[group][score] for episode in per_episode], axis=0).tolist() for score in scores}
        for group, scores in SCORES.items()
    }
    metrics = {
        "command": "world-model",
        "checkpoint": str(checkpoint),
        "stage": config.stage,
        "task": task,
        "blocks": blocks,
        "seeds": seeds,
        "text_encoder": encoder.name_or_path,
        "image_size": config.savi.image_size,
        "history": history,
        "steps": steps,
        "start_frame": start_frame,
        "per_step": per_step,
        "mean": {
            group: {score: float(np.mean(values)) for score, values in scores.items()}
            for group, scores in per_step.items()
        },
        "per_episode": per_episode,
        "instruction_following": {
            "counterfactual": "another instruction of the task family for the same scene, pushing another block",
            "episodes_without_counterfactual": without_counterfactual,
            **{
                kind: {
                    "history_frames": past,
                    "future_frames": future,
                    **summarise_instruction_following(following[kind], bool(savi.config.num_conditioned_slots)),
                    "per_episode": following[kind],
                }
                for kind, (past, future) in windows.items()
            },
        },
    }
    write_json(out_dir / METRICS_FILE, metrics)
    return metrics


@torch.no_grad()
def encode_frames(savi: SAVi, pixels: np.ndarray, episode: HeldOutEpisode, device: str) -> tuple[Tensor, Tensor]:
    """uint8 frames (N, H, W, 3) of the episode's scene (its own, or the counterfactual's from the same first frame)
    -> the frames (N, 3, H, W) in [0, 1] and SAVi's slots of them (N, K, D), encoded from the first."""
    frames = frames_from_uint8(pixels)
    positions = conditioning(savi, episode.first_object_locations, device)
    return frames, savi.encode(to_savi_range(frames)[None].to(device), positions)[0]


@torch.no_grad()
def imagine(
    savi: SAVi,
    world_model: LSlotFormer,
    encoder: FrozenTextEncoder,
    episode: HeldOutEpisode,
    frames: Tensor,
    slots: Tensor,
    start_frame: int,
    history: int,
    steps: int,
) -> Rollout:
    past = slots[start_frame : start_frame + history]
    future = slots[start_frame + history : start_frame + history + steps]
    predicted = world_model.rollout_under(past[None], [episode.instruction], encoder, steps)[0]

    def decode(some_slots: Tensor) -> Tensor:
        reconstruction, _ = savi.decode(some_slots)
        return from_savi_range(reconstruction).cpu()

    return Rollout(
        seed=episode.seed,
        instruction=episode.instruction,
        history_frames=frames[start_frame : start_frame + history],
        history_reconstruction=decode(past),
        real=frames[start_frame + history : start_frame + history + steps],
        reconstruction=decode(future),
        predicted=decode(predicted),
        copy_last=decode(past[-1:]).expand(steps, -1, -1, -1),
        real_slots=future.cpu(),
        predicted_slots=predicted.cpu(),
        last_slots=past[-1].cpu(),
    )


def score_rollout(rollout: Rollout) -> dict:
    """Scores per rollout step (lists of `steps` values)."""

    def slot_mse(slots: Tensor) -> list[float]:
        return (slots - rollout.real_slots).pow(2).mean(dim=(-2, -1)).tolist()

    def image_scores(images: Tensor) -> dict[str, list[float]]:
        return {"psnr": psnr(images, rollout.real).tolist(), "ssim": ssim(images, rollout.real).tolist()}

    return {
        "seed": rollout.seed,
        "instruction": rollout.instruction,
        "prediction": {**image_scores(rollout.predicted), "slot_mse": slot_mse(rollout.predicted_slots)},
        "savi_reconstruction": image_scores(rollout.reconstruction),
        "copy_last_frame": {**image_scores(rollout.copy_last), "slot_mse": slot_mse(rollout.last_slots[None])},
    }


def start_window(kind: str, moving_start_frame: int, history: int, steps: int) -> tuple[list[int], list[int]]:
    """The frames a start kind gives the world model as its history, and the real future frames it is scored on."""
    if kind == "static_start":  # frame 0 repeated, as the policy pads its history when an episode starts
        return [0] * history, list(range(1, 1 + steps))
    first_future = moving_start_frame + history
    return list(range(moving_start_frame, first_future)), list(range(first_future, first_future + steps))


@torch.no_grad()
def follow_instructions(
    world_model: LSlotFormer,
    encoder: FrozenTextEncoder,
    episode: HeldOutEpisode,
    slots: Tensor,
    past: list[int],
    future: list[int],
    order: list[int] | None,
    real_counterfactual: Tensor | None = None,
) -> dict:
    """One episode's rollouts from one start under its own and its counterfactual instruction, scored. `order`: the
    object each conditioned slot starts on (`slot_objects`), None for slots without an identity. `real_counterfactual`
    (steps, K, D): SAVi's slots of the real future under the counterfactual goal, where it was rendered, to compare
    how far the words move the imagination with how far they move the world.

    Each instruction is rolled out on its own (batch of one), so a model that ignores the words gives the two
    bit-identical rollouts.
    """
    history = slots[past][None]
    true, counterfactual = (
        world_model.rollout_under(history, [goal.instruction], encoder, len(future))[0].cpu()
        for goal in (episode.goal, episode.counterfactual)
    )
    last, real_future = slots[past[-1]].cpu(), slots[future].cpu()
    record = {
        "seed": episode.seed,
        "instruction": episode.goal.instruction,
        "counterfactual": episode.counterfactual.instruction,
        **score_instruction_pair(real_future, last, true, counterfactual),
    }
    if real_counterfactual is not None:
        record["real_instruction_change"] = float((real_future - real_counterfactual.cpu()).norm())
        record["real_motion"] = float((real_future - last[None]).norm())
    if order is not None:
        blocks = episode.block_names
        slot_blocks = [blocks[order[slot]] for slot in range(len(blocks))]
        real = real_most_moved_block(episode.object_locations[[past[-1], *future]], len(blocks))
        record["blocks"] = {
            "named": episode.goal.pushed,
            "counterfactual_named": episode.counterfactual.pushed,
            "real_most_moved": None if real is None else blocks[real],
            "true_most_moved": slot_blocks[most_moved_block(true, last, len(blocks))],
            "counterfactual_most_moved": slot_blocks[most_moved_block(counterfactual, last, len(blocks))],
        }
    return record


def score_instruction_pair(real: Tensor, last: Tensor, true: Tensor, counterfactual: Tensor) -> dict:
    """Slot errors (MSE over steps, slots and channels) of the two rollouts (steps, K, D) and of copying `last`
    (K, D) against the real future's slots; how far the true rollout moves from `last`, and how far the
    counterfactual one lies from it (L2 norms over the whole rollout)."""

    def error(slots: Tensor) -> float:
        return float((slots - real).pow(2).mean())

    return {
        "slot_error": {"true": error(true), "counterfactual": error(counterfactual), "copy_last": error(last[None])},
        "imagined_motion": float((true - last).norm()),
        "instruction_change": float((true - counterfactual).norm()),
    }


def most_moved_block(rollout: Tensor, last: Tensor, num_blocks: int) -> int:
    """The block slot (one of the first num_blocks) that a rollout (steps, K, D) moves furthest from `last` (K, D),
    averaged over the steps."""
    return int((rollout[:, :num_blocks] - last[:num_blocks]).norm(dim=-1).mean(dim=0).argmax())


def real_most_moved_block(locations: np.ndarray, num_blocks: int) -> int | None:
    """The block that moves furthest from where it was last seen, averaged over the future: `locations` (1 + steps,
    num_blocks + 1, 2) are the simulator's, the last history frame's first. None where no block moves
    MIN_BLOCK_MOTION."""
    motion = np.linalg.norm(locations[1:, :num_blocks] - locations[0, :num_blocks], axis=-1).mean(axis=0)
    return int(motion.argmax()) if motion.max() >= MIN_BLOCK_MOTION else None


def summarise_instruction_following(records: list[dict], identity: bool) -> dict:
    """Means over the episodes of one start kind, and the ratios between them (see the module's docstring)."""

    def mean(values) -> float:
        values = list(values)
        return float(np.mean(values)) if values else float("nan")

    per_episode = {name: [r["slot_error"][name] for r in records] for name in ("true", "counterfactual", "copy_last")}
    errors = {name: mean(values) for name, values in per_episode.items()}
    summary = {
        "episodes": len(records),
        "slot_error": errors,
        "ratio_true_to_counterfactual": _ratio(errors["true"], errors["counterfactual"]),
        "ratio_interval_95": ratio_interval(per_episode["true"], per_episode["counterfactual"]),
        "instruction_gain": _ratio(errors["counterfactual"] - errors["true"], errors["copy_last"]),
        "motion_change": _ratio(
            mean(r["instruction_change"] for r in records), mean(r["imagined_motion"] for r in records)
        ),
        "most_moved_block": None,
    }
    with_real = [r for r in records if "real_instruction_change" in r]
    if with_real:  # the words' effect on the real future, and how much of it the imagination shows
        real_change = mean(r["real_instruction_change"] for r in with_real)
        summary["real_motion_change"] = _ratio(real_change, mean(r["real_motion"] for r in with_real))
        summary["imagined_to_real_instruction_change"] = _ratio(
            mean(r["instruction_change"] for r in with_real), real_change
        )
        summary["episodes_with_real_counterfactual"] = len(with_real)
    if identity:
        blocks = [r["blocks"] for r in records]
        moving = [b for b in blocks if b["real_most_moved"] is not None]
        summary["most_moved_block"] = {
            "episodes_with_block_motion": len(moving),
            **{
                instruction: {
                    "is_real_most_moved": mean(b[f"{instruction}_most_moved"] == b["real_most_moved"] for b in moving),
                    "is_named": mean(b[f"{instruction}_most_moved"] == b[named] for b in blocks),
                }
                for instruction, named in (("true", "named"), ("counterfactual", "counterfactual_named"))
            },
        }
    return summary


def ratio_interval(true: list[float], counterfactual: list[float], draws: int = 2000) -> list[float]:
    """The 2.5th and 97.5th percentiles of sum(true) / sum(counterfactual) over episodes resampled with replacement
    (a fixed generator, so a report is reproducible); [nan, nan] without episodes."""
    if not true:
        return [float("nan"), float("nan")]
    picks = np.random.default_rng(0).integers(0, len(true), size=(draws, len(true)))
    ratios = np.asarray(true)[picks].sum(axis=1) / np.asarray(counterfactual)[picks].sum(axis=1)
    return [float(v) for v in np.percentile(ratios, [2.5, 97.5])]


def _ratio(numerator: float, denominator: float) -> float:
    return numerator / denominator if denominator else float("nan")


def write_pictures(out_dir: Path, rollouts: list[Rollout]) -> None:
    steps = len(rollouts[0].real)
    rows, row_titles = [], []
    for rollout in rollouts:
        # The last history frame as the camera saw it, and as the slots the world model starts from show it.
        seen, encoded = image_tile(rollout.history_frames[-1]), image_tile(rollout.history_reconstruction[-1])
        for name, first, images in (
            ("real", seen, rollout.real),
            ("SAVi", encoded, rollout.reconstruction),
            ("imagined", encoded, rollout.predicted),
        ):
            rows.append([first, *[image_tile(image) for image in images]])
            row_titles.append(f"{rollout.seed} {name}")
    column_titles = ["last seen", *[f"+{step + 1}" for step in range(steps)]]
    title = "rows per episode: real future, SAVi's reconstruction of it, the world model's imagination"
    save_png(out_dir / GRID_FILE, grid(rows, column_titles, row_titles, title=title))

    history = len(rollouts[0].history_frames)
    video = []
    for t in range(history + steps):
        if t < history:
            # Before the rollout the world model only reads SAVi's slots: show their reconstruction on the right.
            rows = [[image_tile(r.history_frames[t]), image_tile(r.history_reconstruction[t])] for r in rollouts]
            title = f"history frame {t + 1}/{history}"
        else:
            step = t - history
            rows = [[image_tile(r.real[step]), image_tile(r.predicted[step])] for r in rollouts]
            title = f"imagined step {step + 1}/{steps}"
        video.append(grid(rows, ["real", "model"], [str(r.seed) for r in rollouts], title=title))
    save_gif(out_dir / VIDEO_FILE, video, FPS)
