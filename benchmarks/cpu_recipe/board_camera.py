"""Frames of oracle block2block episodes from the Language-Table camera, full view or cropped to the board.

Prototype of a camera-crop option for the simulator: the renderer takes any pinhole intrinsics, so a
"crop" is the native camera with its principal point shifted and its focal lengths scaled so that
only the workspace's pixel box fills the square frame. Blocks then cover ~4x more pixels than in a
resize of the full 320 x 180 view.

    python benchmarks/cpu_recipe/board_camera.py --view reset --size 64 --episodes 40 --out /tmp/g_reset64.npz
"""

import argparse
import time

import numpy as np
import pybullet

from lerobot_slotwm.quality.episodes import ObjectLabeller
from lerobot_slotwm.sim import scene as scene_module
from lerobot_slotwm.sim import tasks
from lerobot_slotwm.sim.env import LanguageTableEnv
from lerobot_slotwm.sim.oracle import ScriptedOracle

# Height of the workspace box's top corners: blocks standing at the edge must stay in view.
BLOCK_TOP_Z = 0.04
CROP_MARGIN_PX = 4.0  # native pixels around the workspace box


# The workspace fills the whole native view, so a crop to it gains nothing; blocks start inside the
# reset region and block2block pushes them towards each other, so they stay near it.
REGION_MARGIN_M = 0.04


def region_pixel_box(region: str) -> tuple[float, float, float, float]:
    """(u0, v0, u1, v1) in native 320 x 180 pixels: the box a table region (and blocks on it) projects into."""
    if region == "workspace":
        low, high = tasks.WORKSPACE_MIN_XY, tasks.WORKSPACE_MAX_XY
    elif region == "reset":
        low, high = (
            tasks.RESET_MIN_XY - REGION_MARGIN_M,
            tasks.RESET_MAX_XY + REGION_MARGIN_M,
        )
    else:
        raise ValueError(f"region must be 'workspace' or 'reset', got {region!r}")
    corners = np.array([[x, y, z] for x in (low[0], high[0]) for y in (low[1], high[1]) for z in (0.0, BLOCK_TOP_Z)])
    pixels = scene_module.project_to_pixels(corners, scene_module.NATIVE_HEIGHT, scene_module.NATIVE_WIDTH)
    u0, v0 = pixels.min(axis=0) - CROP_MARGIN_PX
    u1, v1 = pixels.max(axis=0) + CROP_MARGIN_PX
    return (
        max(u0, 0.0),
        max(v0, 0.0),
        min(u1, scene_module.NATIVE_WIDTH),
        min(v1, scene_module.NATIVE_HEIGHT),
    )


def crop_projection(size: int, box) -> list[float]:
    """OpenGL projection for a size x size image that shows only `box` of the native image (same sign rules as
    scene.projection_matrix)."""
    u0, v0, u1, v1 = box
    fx = scene_module.NATIVE_FX * size / (u1 - u0)
    fy = scene_module.NATIVE_FY * size / (v1 - v0)
    cx = (scene_module.NATIVE_CX - u0) * size / (u1 - u0)
    cy = (scene_module.NATIVE_CY - v0) * size / (v1 - v0)
    near, far = scene_module.CAMERA_NEAR, scene_module.CAMERA_FAR
    rows = np.array(
        [
            [2 * fx / size, 0.0, 1 - 2 * cx / size, 0.0],
            [0.0, 2 * fy / size, 2 * cy / size - 1, 0.0],
            [0.0, 0.0, -(far + near) / (far - near), -2 * far * near / (far - near)],
            [0.0, 0.0, -1.0, 0.0],
        ]
    )
    return rows.T.reshape(-1).tolist()


def render_with_labels(env: LanguageTableEnv, size: int, projection) -> tuple[np.ndarray, np.ndarray]:
    """One getCameraImage call -> uint8 (size, size, 3) frame and int32 body ids."""
    scene = env.scene
    _, _, rgba, _, seg = scene.client.getCameraImage(
        size,
        size,
        viewMatrix=scene._view_matrix,
        projectionMatrix=projection,
        renderer=pybullet.ER_TINY_RENDERER,
    )
    rgba = np.frombuffer(bytes(rgba), dtype=np.uint8) if not isinstance(rgba, np.ndarray) else rgba
    return rgba.reshape(size, size, 4)[:, :, :3].copy(), np.asarray(seg, dtype=np.int32).reshape(size, size)


def collect(view: str, size: int, seeds, num_frames: int, frame_stride: int):
    if view in ("workspace", "reset"):
        projection = crop_projection(size, region_pixel_box(view))
    elif view == "full":
        projection = scene_module.projection_matrix(size, size)
    else:
        raise ValueError(f"--view must be 'reset', 'workspace' or 'full', got {view!r}")
    env = LanguageTableEnv(task="block2block", blocks="4", render_height=8, render_width=8)
    oracle = ScriptedOracle(env)
    labeller = ObjectLabeller(dict(env.scene.segmentation_names))
    all_frames, all_labels = [], []
    for seed in seeds:
        env.reset(seed=seed)
        oracle.reset()
        frames, labels = [], []
        for t in range(num_frames * frame_stride):
            if t % frame_stride == 0:
                frame, body_ids = render_with_labels(env, size, projection)
                frames.append(frame)
                labels.append(labeller(body_ids).astype(np.int8))
            env.step(oracle.act())
        all_frames.append(np.stack(frames))
        all_labels.append(np.stack(labels))
    env.close()
    return np.stack(all_frames), np.stack(all_labels), labeller.object_names


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--view", default="reset", choices=("reset", "workspace", "full"))
    parser.add_argument("--size", type=int, default=64)
    parser.add_argument("--episodes", type=int, default=40)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--frame-stride", type=int, default=2)
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    start = time.perf_counter()
    seeds = range(args.first_seed, args.first_seed + args.episodes)
    frames, labels, names = collect(args.view, args.size, seeds, args.frames, args.frame_stride)
    np.savez_compressed(args.out, frames=frames, labels=labels, object_names=np.array(names))
    fg = labels > 0
    per_object = [(labels == i + 1).mean() * 100 for i in range(len(names))]
    print(
        f"{args.out}: frames {frames.shape}, {time.perf_counter() - start:.1f} s; foreground {fg.mean() * 100:.1f}% "
        f"of pixels; per object % {dict(zip(names, np.round(per_object, 2), strict=True))}"
    )


if __name__ == "__main__":
    main()
