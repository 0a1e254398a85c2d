"""Warm LeRobotDataset item time for the decoder stages' delta indices (num_future=0 and =10 read the same).

python benchmarks/cpu_recipe/session10/item_time.py outputs/reproduce/data/slots local/reproduce_slots
"""

import random
import sys
import time

from lerobot.datasets.factory import resolve_delta_timestamps
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_slotwm.configuration_slotwm import SlotWMConfig

root, repo = sys.argv[1], sys.argv[2]
cfg = SlotWMConfig(stage="action_decoder")
meta = LeRobotDataset(repo, root=root).meta
ds = LeRobotDataset(repo, root=root, delta_timestamps=resolve_delta_timestamps(cfg, meta))
print(len(ds), cfg.observation_delta_indices)
for rep in range(3):
    idx = random.Random(rep).sample(range(len(ds)), 200)
    t = time.perf_counter()
    for i in idx:
        ds[i]
    print(f"item {1000 * (time.perf_counter() - t) / 200:.2f} ms")
