"""Per-frame FG-ARI by frame index of a train_savi.py checkpoint: does the binding hold along the episode?

A slot encoder that binds at frame 0 and then drifts scores well per frame early and badly later; this is what
told T3 (bound at t = 0-1, lost by t = 10) from a loss problem. Works for --condition checkpoints written since
the decoder's resolution became SAViConfig.decoder_resolution (T10 on).

    OMP_NUM_THREADS=1 python benchmarks/cpu_recipe/probe_binding_over_time.py /tmp/g_runs/T3.../savi.pt \
        /tmp/g_reset64_eval.npz
"""

import sys

import numpy as np
import torch
from train_savi import (
    ConditionedSAVi,
    block_centroids,
    to_model_range,
)

from lerobot_slotwm.nn.savi import SAViConfig
from lerobot_slotwm.quality.metrics import fg_ari

SHOWN_FRAMES = (0, 1, 2, 3, 5, 10, 20, 39)


@torch.no_grad()
def main(checkpoint_path: str, eval_path: str) -> None:
    torch.set_num_threads(1)
    checkpoint = torch.load(checkpoint_path)
    fields = dict(
        checkpoint["config"],
        encoder_strides=tuple(checkpoint["config"]["encoder_strides"]),
    )
    config = SAViConfig(**fields)
    model = ConditionedSAVi(config)
    model.load_state_dict(checkpoint["state_dict"])
    model.eval()
    held_out = np.load(eval_path)
    names = [str(name) for name in held_out["object_names"]]
    frames, labels = held_out["frames"], held_out["labels"].astype(np.int64)
    scores = np.zeros(frames.shape[:2])
    for episode in range(len(frames)):
        video = to_model_range(frames[episode])
        model.centroids = block_centroids(labels[episode, :1], names)
        state = model.initial_state(1)
        for t in range(len(video)):
            slots, _, state = model.step(video[t : t + 1], state)
            _, masks = model.decode(slots)
            true = labels[episode, t]
            scores[episode, t] = fg_ari(true, masks[0, :, 0].argmax(0).numpy(), true > 0)
    by_frame = np.nanmean(scores, axis=0)
    shown = [t for t in SHOWN_FRAMES if t < len(by_frame)]
    print("per-frame FG-ARI at t =", shown, ":", np.round(by_frame[shown], 3).tolist())


if __name__ == "__main__":
    main(*sys.argv[1:3])
