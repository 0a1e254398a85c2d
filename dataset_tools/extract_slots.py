"""`extract-slots`: a trained SAVi + an image dataset -> a new dataset of per-frame slots (no images).

SAVi runs recurrently over each WHOLE episode, frame after frame, as it does at inference; the world-model and
action-decoder stages then train on these slots. The output holds `observation.slots` (K x D float32),
`observation.state`, `action`, the task and, if the source has them, `episode_seed` and `observation.object_locations`
(a conditioned SAVi starts each episode from its first frame's), but no images: LeRobot applies
one window of delta indices to every observation key, so images left in would be decoded for nothing at every
training sample. The source dataset is only read.
"""

import argparse

import numpy as np
from tqdm import tqdm

from .arguments import add_output_arguments, output_target
from .background import MIN_AGREEMENT, agreement
from .features import ACTION_KEY, EPISODE_SEED_KEY, FPS, IMAGE_KEY, OBJECT_LOCATIONS_KEY, STATE_KEY
from .source import open_source_dataset
from .writer import OutputTarget, ResumableDatasetWriter

SLOTS_KEY = "observation.slots"
CARRIED_KEYS = (STATE_KEY, ACTION_KEY, EPISODE_SEED_KEY, OBJECT_LOCATIONS_KEY)


def slots_features(source_features: dict, num_slots: int, slot_dim: int) -> dict:
    features = {SLOTS_KEY: {"dtype": "float32", "shape": (num_slots, slot_dim), "names": ["slot", "channel"]}}
    features.update({key: source_features[key] for key in CARRIED_KEYS if key in source_features})
    return features


def extract_slots(
    savi_checkpoint: str,
    source_repo_id: str,
    source_root: str | None,
    target: OutputTarget,
    image_key: str = IMAGE_KEY,
    batch_episodes: int = 8,
    device: str = "cpu",
    resume: bool = False,
    checkpoint_every: int = 100,
) -> int:
    """Write the slots dataset; returns the number of episodes written."""
    import torch

    from lerobot_slotwm.checkpoints import load_savi_from, read_checkpoint

    if batch_episodes < 1:
        raise ValueError(f"--batch-episodes must be >= 1, got {batch_episodes}")
    savi = load_savi_from(*read_checkpoint(savi_checkpoint, f"--savi {savi_checkpoint}"), device)
    source = open_source_dataset(source_repo_id, source_root)
    if image_key not in source.meta.features:
        raise ValueError(
            f"{source.root}: the dataset has no {image_key!r} feature (it has {sorted(source.meta.features)})"
        )
    height, width = source.meta.features[image_key]["shape"][:2]
    size = savi.config.image_size
    if (height, width) != (size, size):
        raise ValueError(
            f"{source.root}: {image_key!r} is {height}x{width}, but the SAVi of {savi_checkpoint} was trained on "
            f"{size}x{size} frames; make the dataset at that size "
            f"(`slotwm-data collect/convert --image-size {size} {size}`)"
        )
    if source.meta.fps != FPS:
        raise ValueError(f"{source.root}: fps is {source.meta.fps}, Language-Table datasets are {FPS} fps")
    reads_positions = bool(savi.config.num_conditioned_slots) and not savi.config.first_slots_from_pixels
    if reads_positions:
        if OBJECT_LOCATIONS_KEY not in source.meta.features:
            raise ValueError(
                f"{source.root}: the SAVi of {savi_checkpoint} starts from the objects' image positions, but the "
                f"dataset has no {OBJECT_LOCATIONS_KEY!r}; only `slotwm-data collect` records it"
            )
        num_objects = source.meta.features[OBJECT_LOCATIONS_KEY]["shape"][0]
        if num_objects != savi.config.num_conditioned_slots:
            raise ValueError(
                f"{source.root}: {OBJECT_LOCATIONS_KEY!r} has {num_objects} objects, but the SAVi of {savi_checkpoint} "
                f"conditions {savi.config.num_conditioned_slots} slots on them"
            )
    features = slots_features(source.meta.features, savi.config.num_slots, savi.config.slot_dim)
    settings = {"command": "extract-slots", "savi": str(savi_checkpoint), "source": str(source.root),
                "image_key": image_key}  # fmt: skip
    episodes = source.meta.episodes
    total = source.meta.total_episodes
    with ResumableDatasetWriter({"train": target}, features, False, settings, resume, checkpoint_every) as writer:
        progress = tqdm(total=total, initial=writer.cursor, unit="episode", desc="extract-slots")
        with progress:
            for first in range(writer.cursor, total, batch_episodes):
                batch = range(first, min(first + batch_episodes, total))
                samples = [
                    [source[i] for i in range(episodes[e]["dataset_from_index"], episodes[e]["dataset_to_index"])]
                    for e in batch
                ]
                first_positions = None
                if reads_positions:
                    first_positions = torch.stack([ep[0][OBJECT_LOCATIONS_KEY] for ep in samples])
                videos = [[s[image_key] for s in ep] for ep in samples]
                if first == writer.cursor:
                    check_background(savi, savi_checkpoint, source.root, videos)
                slots = _encode_episodes(savi, videos, first_positions, device, torch)
                for episode_samples, episode_slots in zip(samples, slots, strict=True):
                    writer.add_episode("train", frames_with(episode_samples, SLOTS_KEY, episode_slots, features))
                writer.advance(batch[-1] + 1)
                progress.update(len(batch))
    return total


def _encode_episodes(savi, episodes: list[list], first_positions, device: str, torch) -> list[np.ndarray]:
    """Run SAVi over several whole episodes at once, frame by frame. Longest first, the batch shrinks as episodes
    end: no slots of padding frames (a batch's longest episode is often twice its mean). `first_positions`
    (E, n, 2): a conditioned SAVi's first-frame object positions (one that finds them in the pixels needs none).
    Returns one (T_e, K, D) float32 array per episode, in the given order."""
    from lerobot_slotwm.nn.pixels import to_savi_range

    order = sorted(range(len(episodes)), key=lambda e: len(episodes[e]), reverse=True)
    lengths = [len(episodes[e]) for e in order]
    per_frame = []
    with torch.no_grad():
        positions = None if first_positions is None else first_positions[order].to(device)
        first_frames = to_savi_range(torch.stack([episodes[e][0] for e in order]).to(device))
        state = savi.initial_state(len(order), positions, first_frames)
        for t in range(lengths[0]):
            active = sum(length > t for length in lengths)
            state = state.first(active)
            frames = to_savi_range(torch.stack([episodes[e][t] for e in order[:active]]).to(device))
            slots, _, state = savi.step(frames, state)
            per_frame.append(slots.cpu().numpy().astype(np.float32))
    by_episode = [None] * len(episodes)
    for rank, e in enumerate(order):
        by_episode[e] = np.stack([per_frame[t][rank] for t in range(lengths[rank])])
    return by_episode


def check_background(savi, savi_checkpoint: str, root, videos: list[list]) -> None:
    """Refuse a SAVi whose static slot draws another scene than these frames show (another camera, another table):
    its slots of them would be meaningless. `videos` are the first episodes' frames, (3, H, W) floats in [0, 1]."""
    if not savi.config.static_slot_background:
        return
    import torch

    from lerobot_slotwm.nn.pixels import frames_to_uint8, from_savi_range

    frames = frames_to_uint8(torch.stack([frame for video in videos for frame in video]))
    shown = agreement(frames, frames_to_uint8(from_savi_range(savi.background.cpu())))
    if shown < MIN_AGREEMENT:
        raise ValueError(
            f"{root}: its frames show the empty scene that the SAVi of {savi_checkpoint} draws at only "
            f"{100 * shown:.0f} % of their pixels (frames of the scene it trained on: {100 * MIN_AGREEMENT:.0f} % or "
            f"more): that SAVi was trained on another camera or scene; train one on this dataset's frames "
            f"(`slotwm-data background` estimates its empty scene)"
        )


def frames_with(samples: list[dict], new_key: str, values: np.ndarray, features: dict) -> list[dict]:
    """An episode's source frames as frames of the output dataset: `values[t]` under `new_key`, and every other
    output feature copied from the source frame (also used by `imagine`)."""
    carried = [key for key in features if key != new_key]
    return [
        {
            new_key: values[t],
            # LeRobot hands 1-element features back as scalars: restore the declared shape.
            **{key: sample[key].numpy().reshape(features[key]["shape"]) for key in carried},
            "task": sample["task"],
        }
        for t, sample in enumerate(samples)
    ]


def register(subcommands: argparse._SubParsersAction) -> None:
    parser = subcommands.add_parser(
        "extract-slots",
        help="Trained SAVi + image dataset -> slots dataset for the world-model and action-decoder stages.",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--savi", required=True, help="A slotwm checkpoint (pretrained_model folder or hub id).")
    parser.add_argument("--dataset-repo-id", required=True, help="Repo id of the source image dataset.")
    parser.add_argument("--dataset-root", default=None, help="Local folder of the source dataset.")
    parser.add_argument("--image-key", default=IMAGE_KEY, help=f"Camera feature SAVi reads (default: {IMAGE_KEY}).")
    parser.add_argument("--batch-episodes", type=int, default=8, help="Episodes encoded together (default: 8).")
    parser.add_argument("--device", default="cpu", help="Torch device (default: cpu).")
    add_output_arguments(parser)
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> None:
    target = output_target(args)
    written = extract_slots(
        args.savi,
        args.dataset_repo_id,
        args.dataset_root,
        target,
        image_key=args.image_key,
        batch_episodes=args.batch_episodes,
        device=args.device,
        resume=args.resume,
        checkpoint_every=args.checkpoint_every,
    )
    print(f"Wrote the slots of {written} episodes to {target.root}")
