"""The trained models the reports score, out of a slotwm stage checkpoint named by the reports' --checkpoint flag.

Reading the checkpoint is `lerobot_slotwm.checkpoints`' job; this binds its errors to --checkpoint. Every stage's
checkpoint holds a SAVi; the world_model and action_decoder ones also hold the world model, which needs the frozen
text encoder named in the checkpoint's config (or a local copy of it, given instead).
"""

import numpy as np
import torch
from torch import Tensor

from lerobot_slotwm.checkpoints import load_savi_from, load_world_model, read_checkpoint
from lerobot_slotwm.configuration_slotwm import SlotWMConfig
from lerobot_slotwm.nn.lslotformer import LSlotFormer
from lerobot_slotwm.nn.savi import SAVi
from lerobot_slotwm.nn.text_encoder import FrozenTextEncoder

__all__ = ["conditioning", "load_savi_from", "load_world_model_from", "read_stage_checkpoint", "slot_objects"]


def read_stage_checkpoint(checkpoint: str) -> tuple[SlotWMConfig, dict]:
    return read_checkpoint(checkpoint, f"--checkpoint {checkpoint}")


def load_world_model_from(
    checkpoint: str, config: SlotWMConfig, state: dict, text_encoder: str | None, device: str
) -> tuple[LSlotFormer, FrozenTextEncoder]:
    return load_world_model(config, state, text_encoder, device, f"--checkpoint {checkpoint}")


def conditioning(savi: SAVi, first_object_locations: np.ndarray, device: str) -> Tensor | None:
    """What `savi.initial_state` starts from for one episode: its first frame's object positions (1, n, 2) if this
    SAVi is conditioned on given positions, else None (one that finds them in the first frame reads its pixels)."""
    if not savi.config.num_conditioned_slots or savi.config.first_slots_from_pixels:
        return None
    return torch.from_numpy(np.asarray(first_object_locations, dtype=np.float32))[None].to(device)


def slot_objects(savi: SAVi, first_frame: np.ndarray, first_object_locations: np.ndarray) -> list[int] | None:
    """Which object (in the simulator's order: the blocks, then the pusher) each conditioned slot of an episode starts
    on, for the scores that compare slots with objects; None for an unconditioned SAVi. Slot i is object i for a SAVi
    given the positions; one that finds them in the first frame (uint8 (H, W, 3)) orders the blocks by hue, so its
    found blocks are matched to the true ones by position (the pusher is the last slot either way)."""
    count = savi.config.num_conditioned_slots
    if not count:
        return None
    if not savi.config.first_slots_from_pixels:
        return list(range(count))
    from scipy.optimize import linear_sum_assignment

    from lerobot_slotwm.nn.locate_objects import locate_objects
    from lerobot_slotwm.nn.pixels import frames_from_uint8, to_savi_range

    frame = to_savi_range(frames_from_uint8(first_frame))[None].to(savi.background.device)
    found = locate_objects(frame, savi.background, count - 1).positions[0, :-1].cpu().numpy()
    true = np.asarray(first_object_locations, dtype=np.float32)[: count - 1]
    slots, blocks = linear_sum_assignment(np.linalg.norm(found[:, None] - true[None], axis=-1))
    return [int(block) for _, block in sorted(zip(slots, blocks, strict=True))] + [count - 1]
