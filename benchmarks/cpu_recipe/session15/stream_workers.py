"""Which frames LeRobot's streaming loader yields with 1 and 2 workers (the first 6 batches' `index`).

python benchmarks/cpu_recipe/session15/stream_workers.py outputs/recipe9/data/slots
"""

import sys

import torch
from lerobot.datasets.streaming_dataset import StreamingLeRobotDataset

dataset = StreamingLeRobotDataset("local/reproduce_slots", root=sys.argv[1], shuffle=True, seed=1000)
for workers in (1, 2):
    batches = iter(torch.utils.data.DataLoader(dataset, batch_size=8, num_workers=workers))
    print(workers, [next(batches)["index"].tolist() for _ in range(6)])
