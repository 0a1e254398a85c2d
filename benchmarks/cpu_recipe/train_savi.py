"""Short CPU trials of SAVi on rendered block2block frames (issue 5's recipe search), scored by FG-ARI / mBO / PSNR.

Trains `lerobot_slotwm.nn.savi.SAVi` on random clips of the frames written by board_camera.py, for a wall-clock
budget, and scores it every --eval-every steps on held-out episodes, run recurrently over each whole episode as
`slotwm-quality savi` does. Levers prototyped here (not in the package yet):

- --saturation-weight L: per-pixel loss weight 1 + L * saturation(target) (max - min of RGB in [0, 1]),
  normalised to mean 1 per image. The blocks are the only saturated pixels (board ~0, floor/arm < 0.05, blocks
  ~0.45), so they count ~L/2 times more. (Weighting by distance from the median frame cannot do this: the blocks
  barely move, so they are in the median frame.)
- --condition: the first frame's slots come from the 4 blocks' centroids (+ 2 learned slots for arm and board),
  SAVi's conditional variant.
- --position-weight W (with --condition): an extra loss W * MSE between a linear read-out of each conditioned slot
  and its block's centroid, at every frame of the clip, so that a slot is trained to keep its block over time.
- --learned-slot-saturation-penalty P (with --condition): an extra loss P x the mean mask of the learned (not
  conditioned) slots over strongly coloured pixels (saturation > 0.3: the blocks, not the board, arm or floor), so that
  the background slot cannot take the blocks away from their conditioned slots.

    OMP_NUM_THREADS=1 python benchmarks/cpu_recipe/train_savi.py --train /tmp/g_reset64_train.npz \
        --eval /tmp/g_reset64_eval.npz --minutes 10 --name T1 --out /tmp/g_runs
"""

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from lerobot_slotwm.nn.savi import SAVi, SAViConfig, SAViState, saturation
from lerobot_slotwm.quality.metrics import fg_ari, mean_best_overlap, psnr

NUM_BLOCKS = 4


def to_model_range(frames_uint8: np.ndarray) -> torch.Tensor:
    """(..., H, W, 3) uint8 -> (..., 3, H, W) floats in [-1, 1]."""
    tensor = torch.from_numpy(frames_uint8).float() / 127.5 - 1.0
    return tensor.movedim(-1, -3)


def block_centroids(labels: np.ndarray, object_names) -> torch.Tensor:
    """(..., H, W) labels -> (..., 4, 2) centroid (y, x) in [0, 1] of each block (label i + 1 = object_names[i])."""
    block_labels = [i + 1 for i, name in enumerate(object_names) if name != "arm"][:NUM_BLOCKS]
    height, width = labels.shape[-2:]
    ys = np.linspace(0, 1, height)[:, None]
    xs = np.linspace(0, 1, width)[None, :]
    out = np.zeros((*labels.shape[:-2], NUM_BLOCKS, 2), dtype=np.float32)
    for j, label in enumerate(block_labels):
        mask = labels == label
        area = mask.sum(axis=(-2, -1)).clip(min=1)
        out[..., j, 0] = (mask * ys).sum(axis=(-2, -1)) / area
        out[..., j, 1] = (mask * xs).sum(axis=(-2, -1)) / area
    return torch.from_numpy(out)


class ConditionedSAVi(SAVi):
    """SAVi whose first slots are an MLP of the blocks' first-frame centroids (4 slots) plus learned slots."""

    def __init__(self, config: SAViConfig):
        super().__init__(config)
        self.position_mlp = nn.Sequential(nn.Linear(2, 256), nn.ReLU(), nn.Linear(256, config.slot_dim))
        self.position_head = nn.Linear(config.slot_dim, 2)
        self.centroids: torch.Tensor | None = None  # set per batch: (B, 4, 2)

    def initial_state(self, batch_size: int, positions=None) -> SAViState:
        state = super().initial_state(batch_size)
        block_slots = self.position_mlp(self.centroids)
        state.slots = torch.cat([block_slots, state.slots[:, NUM_BLOCKS:]], dim=1)
        return state


def weighted_mse(reconstruction: torch.Tensor, target: torch.Tensor, saturation_weight: float) -> torch.Tensor:
    if saturation_weight == 0:
        return F.mse_loss(reconstruction, target)
    weight = 1 + saturation_weight * saturation(target)
    weight = weight / weight.mean(dim=(-2, -1), keepdim=True)
    return (weight * (reconstruction - target) ** 2).mean()


@torch.no_grad()
def evaluate(model: SAVi, frames: np.ndarray, labels: np.ndarray, object_names) -> dict:
    """Recurrent over each whole held-out episode; argmax of decoder masks vs the simulator's labels."""
    model.eval()
    scores = {"fg_ari": [], "fg_ari_per_frame": [], "mbo": [], "psnr": []}
    for episode in range(len(frames)):
        video = to_model_range(frames[episode])  # (T, 3, H, W)
        if isinstance(model, ConditionedSAVi):
            model.centroids = block_centroids(labels[episode, :1], object_names)
        state = model.initial_state(1)
        slot_labels, recons = [], []
        for t in range(len(video)):
            slots, _, state = model.step(video[t : t + 1], state)
            recon, masks = model.decode(slots)
            slot_labels.append(masks[0, :, 0].argmax(dim=0).numpy())
            recons.append(((recon[0] + 1) / 2).clamp(0, 1))
        slot_labels = np.stack(slot_labels)
        true = labels[episode].astype(np.int64)
        fg = true > 0
        scores["fg_ari"].append(fg_ari(true, slot_labels, fg))
        scores["fg_ari_per_frame"].append(
            np.nanmean([fg_ari(a, b, c) for a, b, c in zip(true, slot_labels, fg, strict=True)])
        )
        scores["mbo"].append(mean_best_overlap(true, slot_labels, fg))
        scores["psnr"].append(float(psnr(torch.stack(recons), (video + 1) / 2).mean()))
    model.train()
    return {name: float(np.nanmean(values)) for name, values in scores.items()}


@torch.no_grad()
def save_picture(model: SAVi, frames: np.ndarray, labels, object_names, path: Path) -> None:
    """Rows: frames 0, T/2, T-1 of the first held-out episode; columns: frame, recon, each slot's masked frame."""
    from PIL import Image

    model.eval()
    video = to_model_range(frames[0])
    if isinstance(model, ConditionedSAVi):
        model.centroids = block_centroids(labels[0, :1], object_names)
    state = model.initial_state(1)
    rows = []
    for t in range(len(video)):
        slots, _, state = model.step(video[t : t + 1], state)
        if t in (0, len(video) // 2, len(video) - 1):
            recon, masks = model.decode(slots)
            tiles = [
                frames[0, t],
                (((recon[0] + 1) / 2).clamp(0, 1).permute(1, 2, 0).numpy() * 255).astype(np.uint8),
            ]
            for mask in masks[0, :, 0]:
                tiles.append((frames[0, t] * mask[..., None].numpy()).astype(np.uint8))
            rows.append(np.concatenate(tiles, axis=1))
    picture = np.concatenate(rows, axis=0)
    Image.fromarray(picture).resize((picture.shape[1] * 3, picture.shape[0] * 3), Image.NEAREST).save(path)
    model.train()


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--train", required=True)
    parser.add_argument("--eval", required=True)
    parser.add_argument("--name", required=True)
    parser.add_argument("--out", default="/tmp/g_runs")
    parser.add_argument("--minutes", type=float, default=10)
    parser.add_argument("--max-steps", type=int, default=10**9)
    parser.add_argument("--eval-every", type=int, default=200)
    parser.add_argument("--eval-episodes", type=int, default=4)
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--clip-len", type=int, default=2)
    parser.add_argument("--lr", type=float, default=4e-4)
    parser.add_argument("--warmup", type=int, default=100)
    parser.add_argument("--grad-clip", type=float, default=1.0)
    parser.add_argument("--num-slots", type=int, default=6)
    parser.add_argument("--slot-dim", type=int, default=64)
    parser.add_argument("--enc-channels", type=int, default=32)
    parser.add_argument("--enc-strides", default="2,1,1,1")
    parser.add_argument("--dec-channels", type=int, default=32)
    parser.add_argument("--dec-kernel", type=int, default=5)
    parser.add_argument("--broadcast", type=int, default=8)
    parser.add_argument(
        "--decode-size",
        type=int,
        default=0,
        help="0: full size; else SAViConfig.decoder_resolution",
    )
    parser.add_argument("--saturation-weight", type=float, default=0.0)
    parser.add_argument("--condition", action="store_true")
    parser.add_argument("--position-weight", type=float, default=0.0)
    parser.add_argument("--learned-slot-saturation-penalty", type=float, default=0.0)
    parser.add_argument(
        "--no-lstm",
        action="store_true",
        help="predictor = transformer only (residual by design)",
    )
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    torch.set_num_threads(1)
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    train, held_out = np.load(args.train), np.load(args.eval)
    frames, labels = train["frames"], train["labels"]
    object_names = [str(n) for n in train["object_names"]]
    eval_frames = held_out["frames"][: args.eval_episodes]
    eval_labels = held_out["labels"][: args.eval_episodes]
    size = frames.shape[-2]

    config = SAViConfig(
        image_size=size,
        num_slots=args.num_slots,
        slot_dim=args.slot_dim,
        encoder_channels=args.enc_channels,
        encoder_strides=tuple(int(s) for s in args.enc_strides.split(",")),
        encoder_mlp_dim=args.slot_dim,
        slot_mlp_dim=2 * args.slot_dim,
        init_mlp_dim=2 * args.slot_dim,
        predictor_ff_dim=4 * args.slot_dim,
        predictor_lstm=not args.no_lstm,
        predictor_lstm_dim=2 * args.slot_dim,
        decoder_channels=args.dec_channels,
        decoder_kernel_size=args.dec_kernel,
        decoder_broadcast_size=args.broadcast,
        decoder_resolution=args.decode_size or None,
        clip_len=args.clip_len,
    )
    model = ConditionedSAVi(config) if args.condition else SAVi(config)
    optimizer = torch.optim.Adam(model.parameters(), lr=args.lr)
    out_dir = Path(args.out) / args.name
    out_dir.mkdir(parents=True, exist_ok=True)
    log = open(out_dir / "log.jsonl", "w")  # noqa: SIM115 (flushed per line, open for the whole run)
    print(
        json.dumps({"args": vars(args), "params": sum(p.numel() for p in model.parameters())}),
        file=log,
        flush=True,
    )

    num_episodes, num_frames = frames.shape[:2]
    start, train_seconds, step = time.perf_counter(), 0.0, 0
    budget = args.minutes * 60
    losses = []
    while train_seconds < budget and step < args.max_steps:
        tick = time.perf_counter()
        episodes = rng.integers(0, num_episodes, args.batch)
        starts = rng.integers(0, num_frames - args.clip_len + 1, args.batch)
        clip_index = starts[:, None] + np.arange(args.clip_len)[None]
        video = to_model_range(frames[episodes[:, None], clip_index])
        if args.condition:
            model.centroids = block_centroids(labels[episodes, starts], object_names)
        for group in optimizer.param_groups:
            warm = min(1.0, (step + 1) / args.warmup)
            group["lr"] = args.lr * warm * 0.5 * (1 + math.cos(math.pi * min(1.0, train_seconds / budget)))
        output = model(video)
        loss = weighted_mse(output["recon"], video, args.saturation_weight)
        if args.position_weight:
            clip_centroids = block_centroids(labels[episodes[:, None], clip_index], object_names)
            read_out = model.position_head(output["slots"][:, :, :NUM_BLOCKS])
            loss = loss + args.position_weight * F.mse_loss(read_out, clip_centroids)
        if args.learned_slot_saturation_penalty:
            rgb01 = (video + 1) / 2
            coloured = (rgb01.amax(dim=2) - rgb01.amin(dim=2) > 0.3).float()  # (B, T, H, W)
            learned_mask = output["masks"][:, :, NUM_BLOCKS:, 0].sum(dim=2)  # (B, T, H, W)
            penalty = (learned_mask * coloured).sum() / coloured.sum().clamp(min=1)
            loss = loss + args.learned_slot_saturation_penalty * penalty
        optimizer.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), args.grad_clip)
        optimizer.step()
        losses.append(loss.item())
        step += 1
        train_seconds += time.perf_counter() - tick
        if step % args.eval_every == 0 or train_seconds >= budget or step >= args.max_steps:
            scores = evaluate(model, eval_frames, eval_labels, object_names)
            record = {
                "step": step,
                "train_s": round(train_seconds, 1),
                "wall_s": round(time.perf_counter() - start, 1),
                "frames_per_s": round(step * args.batch * args.clip_len / train_seconds, 2),
                "loss": round(float(np.mean(losses[-50:])), 5),
                **{k: round(v, 4) for k, v in scores.items()},
            }
            losses_tail = record
            print(json.dumps(record), file=log, flush=True)
            print(args.name, json.dumps(record), flush=True)
    save_picture(model, eval_frames, eval_labels, object_names, out_dir / "slots.png")
    torch.save({"config": vars(config), "state_dict": model.state_dict()}, out_dir / "savi.pt")
    print(args.name, "final", json.dumps(losses_tail), flush=True)


if __name__ == "__main__":
    main()
