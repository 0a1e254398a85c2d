"""`slotwm-data background`: the empty scene as the per-pixel median of a dataset's frames, and its refusals."""

import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from PIL import Image

from dataset_tools.background import write_background
from dataset_tools.cli import main

SIZE = 16
FEATURES = {
    "observation.images.rgb": {"dtype": "image", "shape": (SIZE, SIZE, 3), "names": ["height", "width", "channels"]}
}


def scene() -> np.ndarray:
    """A board (a gradient, so that a shifted camera shows) on a floor."""
    image = np.zeros((SIZE, SIZE, 3), dtype=np.uint8)
    image[..., 0] = np.linspace(40, 220, SIZE, dtype=np.uint8)[None, :]
    image[..., 1] = np.linspace(30, 200, SIZE, dtype=np.uint8)[:, None]
    image[..., 2] = 90
    return image


def write_episodes(root, episodes: int, frames: int = 12, moving_camera: bool = False):
    """Each episode: a block (a yellow square) somewhere, and an arm (a white bar) that moves along its frames."""
    rng = np.random.default_rng(0)
    dataset = LeRobotDataset.create(repo_id="local/bg", fps=10, features=FEATURES, root=root, use_videos=False)
    for _ in range(episodes):
        row, column = rng.integers(0, SIZE - 3, 2)
        for t in range(frames):
            frame = scene()
            frame[row : row + 3, column : column + 3] = (250, 250, 40)
            frame[: SIZE // 2, t % SIZE] = 255
            if moving_camera:
                frame = np.roll(frame, rng.integers(-4, 5, 2), axis=(0, 1))
            dataset.add_frame({"observation.images.rgb": frame, "task": "push the yellow block"})
        dataset.save_episode()
    dataset.finalize()
    return root


def test_the_median_of_many_episodes_is_the_empty_scene(tmp_path):
    root = write_episodes(tmp_path / "data", episodes=12)
    out = tmp_path / "background.png"
    agreement = write_background("local/bg", root, out, num_frames=100)
    assert np.array_equal(np.array(Image.open(out)), scene())  # bit-exact: neither block nor arm is left
    assert 0.8 < agreement < 1


def test_too_few_episodes_are_refused_with_what_to_pass_instead(tmp_path):
    root = write_episodes(tmp_path / "data", episodes=3, frames=40)
    out = tmp_path / "background.png"
    with pytest.raises(ValueError, match=r"3 episodes of 120 frames are too few .* --policy.background_image"):
        write_background("local/bg", root, out, num_frames=100)
    assert not out.exists() and not list(tmp_path.glob("*.partial"))


def test_a_moving_camera_is_refused(tmp_path, capsys):
    root = write_episodes(tmp_path / "data", episodes=12, moving_camera=True)
    out = tmp_path / "background.png"
    code = main(["background", "--dataset-repo-id=local/bg", f"--dataset-root={root}", f"--out={out}", "--frames=100"])
    assert code == 1
    message = capsys.readouterr().err
    assert "the camera or the light seems to move" in message and "--policy.background_image" in message
    assert not out.exists()


def test_an_existing_picture_is_kept(tmp_path):
    out = tmp_path / "background.png"
    out.write_bytes(b"mine")
    with pytest.raises(FileExistsError, match="exists"):
        write_background("local/bg", tmp_path / "no_dataset", out)
    assert out.read_bytes() == b"mine"
