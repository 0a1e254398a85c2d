"""`imagine`: a trained world model + a slots dataset -> the same dataset with each frame's imagined future added.

The action decoder reads the frozen world model's rollout from every training window, and on a CPU that rollout is
most of a decoder step (measured: 0.300 of 0.326 s at batch 32). The world model
does not change while the decoder trains, so its rollout from each frame is the same at every epoch: this command
computes it once per frame and stores it as `observation.imagined_slots` ((rollout, K, D) float32), which the
action-decoder stage then reads instead of rolling out (it checks its first batch against a live rollout). The history
window is the one LeRobot gives the decoder: the last `history` frames, the episode's first frame repeated before its
start; with `--from-current`, the frame itself repeated (for a decoder trained with
`--policy.action_decoder.rollout_from_current=true`).

LeRobot reads every `observation.*` key over the stage's history window, so a batch holds the stored rollouts of
the whole window; the decoder takes the current frame's. The policy does not declare the key as an input, so
lerobot-eval, whose env has no such observation, runs it from the camera as before.
The source dataset is only read.
"""

import argparse

import numpy as np
from tqdm import tqdm

from .arguments import add_output_arguments, output_target
from .extract_slots import CARRIED_KEYS, SLOTS_KEY, frames_with
from .source import open_source_dataset
from .writer import OutputTarget, ResumableDatasetWriter

IMAGINED_SLOTS_KEY = "observation.imagined_slots"


def imagined_features(source_features: dict, rollout: int, num_slots: int, slot_dim: int) -> dict:
    features = {key: source_features[key] for key in (SLOTS_KEY, *CARRIED_KEYS) if key in source_features}
    features[IMAGINED_SLOTS_KEY] = {
        "dtype": "float32", "shape": (rollout, num_slots, slot_dim), "names": ["step", "slot", "channel"],
    }  # fmt: skip
    return features


def imagine_dataset(
    world_model_checkpoint: str,
    source_repo_id: str,
    source_root: str | None,
    target: OutputTarget,
    text_encoder: str | None = None,
    batch_frames: int = 256,
    device: str = "cpu",
    resume: bool = False,
    checkpoint_every: int = 100,
    from_current: bool = False,
) -> int:
    """Write the slots dataset with its imagined futures; returns the number of episodes written."""
    import torch

    from lerobot_slotwm.checkpoints import load_world_model, read_checkpoint

    if batch_frames < 1:
        raise ValueError(f"--batch-frames must be >= 1, got {batch_frames}")
    named = f"--world-model {world_model_checkpoint}"
    config, state = read_checkpoint(world_model_checkpoint, named)
    world_model, encoder = load_world_model(config, state, text_encoder, device, named)
    source = open_source_dataset(source_repo_id, source_root)
    slots_feature = source.meta.features.get(SLOTS_KEY)
    if slots_feature is None:
        raise ValueError(
            f"{source.root}: the dataset has no {SLOTS_KEY!r} feature (it has {sorted(source.meta.features)}); "
            f"make it with `slotwm-data extract-slots` from the SAVi of {world_model_checkpoint}"
        )
    if tuple(slots_feature["shape"]) != (config.savi.num_slots, config.savi.slot_dim):
        raise ValueError(
            f"{source.root}: {SLOTS_KEY!r} is {tuple(slots_feature['shape'])}, but the world model of "
            f"{world_model_checkpoint} reads {(config.savi.num_slots, config.savi.slot_dim)} (num_slots, slot_dim)"
        )
    history, rollout = config.world_model.history, config.world_model.rollout
    features = imagined_features(source.meta.features, rollout, config.savi.num_slots, config.savi.slot_dim)
    settings = {
        "command": "imagine", "world_model": str(world_model_checkpoint), "source": str(source.root),
        "from_current": from_current,
    }  # fmt: skip
    episodes = source.meta.episodes
    total = source.meta.total_episodes
    with ResumableDatasetWriter({"train": target}, features, False, settings, resume, checkpoint_every) as writer:
        with tqdm(total=total, initial=writer.cursor, unit="episode", desc="imagine") as progress:
            for e in range(writer.cursor, total):
                start, end = episodes[e]["dataset_from_index"], episodes[e]["dataset_to_index"]
                samples = [source[i] for i in range(start, end)]
                slots = torch.stack([s[SLOTS_KEY] for s in samples]).to(device)  # (T, K, D)
                imagined = _imagine_episode(
                    world_model, encoder, slots, samples[0]["task"], history, rollout, batch_frames, from_current
                )
                writer.add_episode("train", frames_with(samples, IMAGINED_SLOTS_KEY, imagined, features))
                writer.advance(e + 1)
                progress.update(1)
    return total


def _imagine_episode(
    world_model, encoder, slots, instruction: str, history: int, rollout: int, batch_frames: int, from_current: bool
):
    """(T, K, D) slots of one episode -> (T, rollout, K, D) float32: the rollout from every frame's window (or from
    the frame alone, repeated over the window)."""
    import torch

    frames = torch.arange(len(slots))
    offsets = torch.zeros(history, dtype=torch.long) if from_current else torch.arange(1 - history, 1)
    windows = (frames[:, None] + offsets[None]).clamp(min=0)  # (T, history), as LeRobot pads
    out = []
    with torch.no_grad():
        for first in range(0, len(slots), batch_frames):
            batch = slots[windows[first : first + batch_frames]]  # (b, history, K, D)
            out.append(world_model.rollout_under(batch, [instruction] * len(batch), encoder, rollout))
    return torch.cat(out).cpu().numpy().astype(np.float32)


def register(subcommands: argparse._SubParsersAction) -> None:
    parser = subcommands.add_parser(
        "imagine",
        help="Trained world model + slots dataset -> the same dataset with every frame's imagined future added.",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--world-model", required=True, help="A world_model-stage slotwm checkpoint (folder or hub id)."
    )
    parser.add_argument("--dataset-repo-id", required=True, help="Repo id of the source slots dataset.")
    parser.add_argument("--dataset-root", default=None, help="Local folder of the source slots dataset.")
    parser.add_argument(
        "--text-encoder", default=None, help="Local copy of the checkpoint's text encoder (default: its own)."
    )
    parser.add_argument("--batch-frames", type=int, default=256, help="Frames rolled out together (default: 256).")
    parser.add_argument("--device", default="cpu", help="Torch device (default: cpu).")
    parser.add_argument(
        "--from-current",
        action="store_true",
        help="Roll out from each frame alone, repeated over the history window: the rollouts a decoder trained "
        "with --policy.action_decoder.rollout_from_current=true reads.",
    )
    add_output_arguments(parser)
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> None:
    target = output_target(args)
    written = imagine_dataset(
        args.world_model,
        args.dataset_repo_id,
        args.dataset_root,
        target,
        text_encoder=args.text_encoder,
        batch_frames=args.batch_frames,
        device=args.device,
        resume=args.resume,
        checkpoint_every=args.checkpoint_every,
        from_current=args.from_current,
    )
    print(f"Wrote the imagined futures of {written} episodes to {target.root}")
