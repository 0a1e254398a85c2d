"""The batched image embedding writes the same episodes as LeRobot's frame-by-frame one."""

import lerobot.datasets.dataset_writer as dataset_writer
import numpy as np
import pyarrow.parquet as pq
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from dataset_tools.episode_embedding import episodes_embedded_at_once

FEATURES = {
    "observation.images.rgb": {"dtype": "image", "shape": (8, 8, 3), "names": ["height", "width", "channels"]},
    "observation.state": {"dtype": "float32", "shape": (4,), "names": None},
}


def write_dataset(root, seed: int = 0):
    rng = np.random.default_rng(seed)
    dataset = LeRobotDataset.create(repo_id="local/embedding", fps=10, features=FEATURES, root=root, use_videos=False)
    for length in (3, 5):
        for _ in range(length):
            dataset.add_frame({
                "observation.images.rgb": rng.integers(0, 256, (8, 8, 3), dtype=np.uint8),
                "observation.state": rng.standard_normal(4).astype(np.float32), "task": "push the red block",
            })  # fmt: skip
        dataset.save_episode()
    dataset.finalize()
    return pq.read_table(sorted((root / "data").rglob("*.parquet")))


def test_episodes_embedded_at_once_are_lerobots_episodes_and_the_patch_is_undone(tmp_path):
    lerobots = dataset_writer.embed_images
    plain = write_dataset(tmp_path / "plain")
    with episodes_embedded_at_once():
        assert dataset_writer.embed_images is not lerobots
        batched = write_dataset(tmp_path / "batched")
    assert dataset_writer.embed_images is lerobots
    assert batched.equals(plain)
    images = batched.column("observation.images.rgb").to_pylist()
    assert len(images) == 8 and all(image["bytes"] for image in images)  # the PNG bytes are in the table
    assert not write_dataset(tmp_path / "other_seed", seed=1).equals(plain)  # the comparison can tell
