"""Saving episodes through ResumableDatasetWriter with LeRobot's per-frame image embedding, none, or ours (batched).

200 synthetic 25-frame episodes with a slots dataset's features (those of the dataset given), two rounds.

    OMP_NUM_THREADS=1 python benchmarks/cpu_recipe/session15/writer_embedding.py outputs/recipe9/data/slots
"""

import shutil
import sys
import tempfile
import time
from pathlib import Path

import lerobot.datasets.dataset_writer as dataset_writer
import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from dataset_tools import episode_embedding
from dataset_tools.writer import OutputTarget, ResumableDatasetWriter

EPISODES, LENGTH = 200, 25
DEFAULT_KEYS = ("timestamp", "frame_index", "episode_index", "index", "task_index")

source = LeRobotDataset("local/reproduce_slots", root=sys.argv[1])
features = {key: value for key, value in source.meta.features.items() if key not in DEFAULT_KEYS}
rng = np.random.default_rng(0)
frames = [
    {key: rng.standard_normal(ft["shape"]).astype(ft["dtype"]) for key, ft in features.items()} | {"task": "push"}
    for _ in range(LENGTH)
]
lerobots = dataset_writer.embed_images
ways = {"lerobot": lerobots, "none": lambda dataset: dataset, "batched": episode_embedding._embed_episode_at_once}
work = Path(tempfile.mkdtemp())
for round_ in (1, 2):
    for name, embed in ways.items():
        # The writer installs the batched embedding while it writes: point that at the way measured.
        episode_embedding._embed_episode_at_once = embed
        root = work / name
        start = time.perf_counter()
        with ResumableDatasetWriter({"train": OutputTarget("local/bench", root)}, features, False, {}, False) as w:
            for e in range(EPISODES):
                w.add_episode("train", [dict(frame) for frame in frames])  # LeRobot pops the task
                w.advance(e + 1)
        print(f"round {round_} {name}: {1000 * (time.perf_counter() - start) / EPISODES:.1f} ms per episode")
        shutil.rmtree(root)
shutil.rmtree(work)
