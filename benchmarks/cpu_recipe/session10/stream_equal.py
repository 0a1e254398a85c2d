"""Do StreamingLeRobotDataset's items equal the map-style LeRobotDataset's at the same index (decoder deltas)?

    python benchmarks/cpu_recipe/session10/stream_equal.py \
        outputs/reproduce/data/slots local/reproduce_slots action_decoder
"""

import itertools
import sys

import torch
from lerobot.datasets.factory import resolve_delta_timestamps
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.datasets.streaming_dataset import StreamingLeRobotDataset

from lerobot_slotwm.configuration_slotwm import SlotWMConfig

root, repo, stage = sys.argv[1], sys.argv[2], sys.argv[3]
cfg = SlotWMConfig(stage=stage)
meta = LeRobotDataset(repo, root=root).meta
dt = resolve_delta_timestamps(cfg, meta)
ms = LeRobotDataset(repo, root=root, delta_timestamps=dt)
st = StreamingLeRobotDataset(repo, root=root, delta_timestamps=dt)
bad = 0
idxs = []
for item in itertools.islice(iter(st), 300):
    ref = ms[int(item["index"])]
    idxs.append(int(item["index"]))
    for k, v in ref.items():
        if isinstance(v, torch.Tensor) and not torch.equal(v, torch.as_tensor(item[k]).to(v.dtype).reshape(v.shape)):
            bad += 1
            print("differs", k, int(item["index"]), v.flatten()[:6], item[k].flatten()[:6])
            break
print(
    "items",
    len(idxs),
    "differing",
    bad,
    "first indices",
    idxs[:12],
    "distinct episodes",
    len({int(ms[i]["episode_index"]) for i in idxs[:100]}),
)
