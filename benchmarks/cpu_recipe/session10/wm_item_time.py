"""World-model stage (16-frame windows): map-style vs streaming item time, same process."""

import random
import time

from lerobot.datasets.factory import resolve_delta_timestamps
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.datasets.streaming_dataset import StreamingLeRobotDataset

from lerobot_slotwm.configuration_slotwm import SlotWMConfig

root, repo = "outputs/tracking/data/slots", "local/tracking_slots"
cfg = SlotWMConfig(stage="world_model")
meta = LeRobotDataset(repo, root=root).meta
dt = resolve_delta_timestamps(cfg, meta)
ms = LeRobotDataset(repo, root=root, delta_timestamps=dt)
st = StreamingLeRobotDataset(repo, root=root, delta_timestamps=dt)
it = iter(st)
[next(it) for _ in range(1100)]
for rep in range(2):
    idx = random.Random(rep).sample(range(len(ms)), 200)
    t = time.perf_counter()
    [ms[i] for i in idx]
    a = (time.perf_counter() - t) / 200
    t = time.perf_counter()
    [next(it) for _ in range(200)]
    b = (time.perf_counter() - t) / 200
    print(f"map {1000 * a:.2f} ms  streaming {1000 * b:.2f} ms  ratio {a / b:.1f}")
