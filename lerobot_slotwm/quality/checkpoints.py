"""The trained models the reports score, read out of a slotwm stage checkpoint without building the whole policy.

Every stage's checkpoint holds a SAVi; the world_model and action_decoder ones also hold the world model, which needs
the frozen text encoder named in the checkpoint's config (or a local copy of it, given instead).
"""

from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from lerobot_slotwm.configuration_slotwm import SlotWMConfig
from lerobot_slotwm.modeling_slotwm import STAGE_MODULES, module_state, read_checkpoint
from lerobot_slotwm.nn.lslotformer import LSlotFormer
from lerobot_slotwm.nn.savi import SAVi
from lerobot_slotwm.nn.text_encoder import FrozenTextEncoder

WORLD_MODEL_STAGES = tuple(stage for stage, modules in STAGE_MODULES.items() if "world_model" in modules)


def read_stage_checkpoint(checkpoint: str) -> tuple[SlotWMConfig, dict]:
    """`read_checkpoint`, with an error that names --checkpoint when it is neither a folder nor a reachable hub id."""
    if Path(checkpoint).expanduser().is_dir():
        return read_checkpoint(str(Path(checkpoint).expanduser()))
    try:
        return read_checkpoint(checkpoint)
    except (ValueError, OSError) as error:
        raise FileNotFoundError(
            f"--checkpoint {checkpoint} is not a folder, and as a hub id it could not be loaded ({error}). Pass a "
            f"checkpoint folder (.../checkpoints/last/pretrained_model)"
        ) from error


def load_savi_from(config: SlotWMConfig, state: dict, device: str) -> SAVi:
    savi = SAVi(config.savi)
    savi.load_state_dict(module_state(state, "savi"))
    return savi.to(device).eval()


def conditioning(savi: SAVi, first_object_locations: np.ndarray, device: str) -> Tensor | None:
    """What `savi.initial_state` starts from for one episode: its first frame's object positions (1, n, 2) if this
    SAVi is conditioned, else None."""
    if not savi.config.num_conditioned_slots:
        return None
    return torch.from_numpy(np.asarray(first_object_locations, dtype=np.float32))[None].to(device)


def load_world_model_from(
    checkpoint: str, config: SlotWMConfig, state: dict, text_encoder: str | None, device: str
) -> tuple[LSlotFormer, FrozenTextEncoder]:
    """The world model and its text encoder; `text_encoder` (a folder or name) replaces the checkpoint's own."""
    if config.stage not in WORLD_MODEL_STAGES:
        raise ValueError(
            f"--checkpoint {checkpoint} is a stage {config.stage!r} checkpoint, which has no world model; pass the "
            f"checkpoint of a stage in {list(WORLD_MODEL_STAGES)}"
        )
    name = text_encoder or config.text_encoder
    try:
        encoder = FrozenTextEncoder(name, device=device)
    except OSError as error:
        raise OSError(f"{error} (or pass a local copy with --text-encoder FOLDER)") from error
    weights = module_state(state, "world_model")
    trained_dim = weights["text_in.weight"].shape[1]
    if encoder.dim != trained_dim:
        raise ValueError(
            f"--text-encoder {name} gives {encoder.dim}-d embeddings, but the world model of {checkpoint} was "
            f"trained on {trained_dim}-d ones from {config.text_encoder!r}: pass a copy of that encoder"
        )
    world_model = LSlotFormer(config.world_model, config.savi.slot_dim, encoder.dim, config.savi.num_slots)
    world_model.load_state_dict(weights)
    return world_model.to(device).eval(), encoder
