"""extract-slots' SAVi over 64 whole episodes: padded batches (before Session 15) against the shrinking batch.

OMP_NUM_THREADS=1 python benchmarks/cpu_recipe/session15/extract_encoding.py outputs/recipe9
"""

import sys
import time

import numpy as np
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from dataset_tools.extract_slots import _encode_episodes
from lerobot_slotwm.modeling_slotwm import load_savi

EPISODES = 64


def padded(savi, episodes, first_positions):
    """The former encoding: every episode padded with its last frame to the batch's longest."""
    lengths = [len(frames) for frames in episodes]
    video = torch.stack([torch.stack(frames + [frames[-1]] * (max(lengths) - len(frames))) for frames in episodes])
    with torch.no_grad():
        state = savi.initial_state(len(episodes), first_positions)
        per_frame = []
        for t in range(video.shape[1]):
            slots, _, state = savi.step(video[:, t] * 2 - 1, state)
            per_frame.append(slots)
    slots = torch.stack(per_frame, dim=1).numpy()
    return [slots[e, :length] for e, length in enumerate(lengths)]


recipe = sys.argv[1]
savi, _ = load_savi(f"{recipe}/train/savi_long_clips/checkpoints/last/pretrained_model")
source = LeRobotDataset("local/reproduce_demos", root=f"{recipe}/data/demos")
spans = [(e["dataset_from_index"], e["dataset_to_index"]) for e in source.meta.episodes][:EPISODES]
samples = [[source[i] for i in range(start, end)] for start, end in spans]
print("frames", sum(len(episode) for episode in samples))
for round_ in (1, 2):
    reference = None
    for name, batch in (("padded", 8), ("shrinking", 8), ("shrinking", 16), ("shrinking", 32)):
        start, encoded = time.perf_counter(), []
        for first in range(0, EPISODES, batch):
            episodes = samples[first : first + batch]
            positions = torch.stack([episode[0]["observation.object_locations"] for episode in episodes])
            frames = [[sample["observation.images.rgb"] for sample in episode] for episode in episodes]
            if name == "padded":
                encoded += padded(savi, frames, positions)
            else:
                encoded += _encode_episodes(savi, frames, positions, "cpu", torch)
        seconds = time.perf_counter() - start
        reference = reference or encoded
        difference = max(float(np.abs(a - b).max()) for a, b in zip(encoded, reference, strict=True))
        print(f"round {round_} {name} batch {batch}: {seconds:.2f} s, max abs difference to padded {difference}")
