"""SlotWMPolicy: SAVi slots -> LSlotFormer rollout under the instruction -> action decoder, as a LeRobot policy.

Training runs one stage at a time (see configuration_slotwm.py); the modules of the earlier stages are loaded from
`init_from`, frozen and kept in eval mode. A checkpoint holds the modules of its stage and of the stages before it, so
the action-decoder checkpoint alone is the whole policy.

At inference (`select_action`) the policy sees one camera frame per step. It runs SAVi one step (predictor, then slot
attention) from the slots it kept from the previous frame, keeps the last `world_model.history` slot frames (repeating
the first at an episode start, as LeRobot pads training windows), rolls the world model forward under the
instruction and decodes the action. `reset()` forgets all of that between episodes.
"""

import contextvars
from pathlib import Path

import numpy as np
import torch
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import ACTION
from PIL import Image
from torch import Tensor, nn

from lerobot_slotwm.checkpoints import (
    HUB_ARGUMENTS,
    STAGE_MODULES,
    WORLD_MODEL_STAGES,
    checkpoint_folder,
    module_state,
    read_checkpoint,
    read_config,
    readable_weights,
)
from lerobot_slotwm.configuration_slotwm import STAGES, SlotWMConfig
from lerobot_slotwm.nn.action_decoder import ActionDecoder, behaviour_cloning_loss
from lerobot_slotwm.nn.lslotformer import LSlotFormer, make_histories_static, slot_loss
from lerobot_slotwm.nn.pixels import frames_from_uint8, to_savi_range
from lerobot_slotwm.nn.savi import SAVi, SAViState
from lerobot_slotwm.nn.text_encoder import FrozenTextEncoder

# True while `from_pretrained` builds the policy: the weights then come from the checkpoint, not from init_from.
_loading_pretrained = contextvars.ContextVar("slotwm_loading_pretrained", default=False)

# Per stage, the fields that shape no weight: SAVi's clips, losses, tracking prior's width and where its first slots
# start; how the world model's training windows were made. A fine-tune may change them, and a later stage takes them
# from its init_from checkpoint, so its configs need not repeat them and its saved config says how each stage trained.
TRAINING_FIELDS = {
    "savi": (
        "clip_len",
        "saturation_loss_weight",
        "foreground_loss_weight",
        "tracking_width",
        "first_slots_from_pixels",
    ),
    "world_model": ("static_history_fraction",),
}
# How far (relative to the slots' largest magnitude) a stored rollout may be from a live one: batching changes the
# float rounding, another world model changes far more.
IMAGINED_TOLERANCE = 1e-4


class SlotWMPolicy(PreTrainedPolicy):
    config_class = SlotWMConfig
    name = "slotwm"

    def __init__(self, config: SlotWMConfig, dataset_stats=None, **kwargs):
        super().__init__(config)
        if config.init_from is None and config.stage != "savi" and not _loading_pretrained.get():
            previous = STAGES[STAGES.index(config.stage) - 1]
            raise ValueError(
                f"--policy.stage={config.stage} starts from a trained {previous}: pass its checkpoint with "
                f"--policy.init_from=<outputs/.../checkpoints/last/pretrained_model or a hub id>"
            )
        config.validate_features()
        self.config = config
        self.savi = SAVi(config.savi)
        self.text_encoder: FrozenTextEncoder | None = None
        if config.stage != "savi":
            self.text_encoder = FrozenTextEncoder(config.text_encoder)
            self.world_model = LSlotFormer(
                config.world_model, config.savi.slot_dim, self.text_encoder.dim, config.savi.num_slots
            )
        if config.stage == "action_decoder":
            action_dim = config.action_feature.shape[0] if config.action_feature else 2
            self.action_decoder = ActionDecoder(
                config.action_decoder, config.savi.slot_dim, self.text_encoder.dim, action_dim, config.savi.num_slots
            )
        if config.init_from is not None and not _loading_pretrained.get():
            self._load_previous_stage(config.init_from)  # for the savi stage: fine-tuning a SAVi
        if config.savi.static_slot_background and not _loading_pretrained.get():
            self._set_savi_background()
        for module in self.frozen_modules():
            module.requires_grad_(False)
        self._imagined_future_checked = False
        self.train()
        self.reset()

    @classmethod
    def from_pretrained(cls, pretrained_name_or_path, *, config: SlotWMConfig | None = None, **kwargs):
        """LeRobot's loader, strict by default (a checkpoint must hold every module of its stage), on the folder that
        `checkpoint_folder` finds: a missing folder, a hub id that cannot be fetched or another policy's checkpoint
        get our errors, not LeRobot's."""
        kwargs.setdefault("strict", True)
        named = str(pretrained_name_or_path)
        folder = checkpoint_folder(named, named, **{key: kwargs[key] for key in HUB_ARGUMENTS if key in kwargs})
        saved = read_config(folder, named)
        # The world model's weights fit the pooled instruction and its token states alike: a config that reads the
        # other way would run them silently on text they never saw.
        trained = saved.world_model.text_tokens
        if config is not None and saved.stage in WORLD_MODEL_STAGES and config.world_model.text_tokens != trained:
            raise ValueError(
                f"{named}: its world model was trained with --policy.world_model.text_tokens={trained} (checkpoint), "
                f"this config has --policy.world_model.text_tokens={not trained} (here); pass the checkpoint's value"
            )
        token = _loading_pretrained.set(True)
        try:
            return super().from_pretrained(folder, config=config or saved, **kwargs)
        finally:
            _loading_pretrained.reset(token)

    @classmethod
    def _load_as_safetensor(cls, model, model_file: str, map_location: str, strict: bool):
        with readable_weights(Path(model_file)):
            return super()._load_as_safetensor(model, model_file, map_location, strict)

    # --- stages -----------------------------------------------------------------------------------------------------

    def trained_module(self) -> nn.Module:
        return getattr(self, self.config.stage)

    def frozen_modules(self) -> list[nn.Module]:
        return [getattr(self, name) for name in STAGE_MODULES[self.config.stage][:-1]]

    def train(self, mode: bool = True):
        """LeRobot calls train() every step: the frozen modules stay in eval mode whatever it asks."""
        super().train(mode)
        for module in self.frozen_modules():
            module.eval()
        return self

    def get_optim_params(self):
        return self.trained_module().parameters()

    def _load_previous_stage(self, init_from: str) -> None:
        """Copy the trained modules of an earlier stage's checkpoint, after checking it fits this config (the savi
        stage copies the checkpoint's SAVi itself, to fine-tune it with other training fields)."""
        previous, state = read_checkpoint(init_from, f"--policy.init_from={init_from}")
        fine_tune = self.config.stage == "savi"
        needed = STAGE_MODULES[self.config.stage] if fine_tune else STAGE_MODULES[self.config.stage][:-1]
        if not set(needed) <= set(STAGE_MODULES[previous.stage]):
            raise ValueError(
                f"--policy.init_from={init_from} is a stage {previous.stage!r} checkpoint, which has no trained "
                f"{needed[-1]}; --policy.stage={self.config.stage} needs the checkpoint of stage {needed[-1]!r}"
            )
        if not fine_tune:
            for sub in needed:
                for name in TRAINING_FIELDS.get(sub, ()):
                    setattr(getattr(self.config, sub), name, getattr(getattr(previous, sub), name))
        mismatches = [
            f"--policy.{sub}.{name}={value!r} (checkpoint) vs {getattr(getattr(self.config, sub), name)!r} (here)"
            for sub in needed
            for name, value in vars(getattr(previous, sub)).items()
            if getattr(getattr(self.config, sub), name) != value and name not in TRAINING_FIELDS.get(sub, ())
        ]
        if "world_model" in needed and previous.text_encoder != self.config.text_encoder:
            mismatches.append(
                f"--policy.text_encoder={previous.text_encoder!r} (checkpoint) vs {self.config.text_encoder!r}"
            )
        if mismatches:
            raise ValueError(
                f"--policy.init_from={init_from} was trained with other sizes than this config; pass the "
                f"checkpoint's values: " + "; ".join(mismatches)
            )
        for name in needed:
            getattr(self, name).load_state_dict(module_state(state, name))

    def _set_savi_background(self) -> None:
        """A SAVi trained from scratch reads its static slot's picture from --policy.background_image; one loaded
        from init_from already has it."""
        path = self.config.background_image
        if self.config.init_from is not None:
            if path is not None:
                raise ValueError(
                    f"--policy.background_image={path}: the SAVi of --policy.init_from={self.config.init_from} "
                    f"keeps the picture it trained with; leave --policy.background_image out"
                )
            return
        if path is None:
            raise ValueError(
                "--policy.savi.static_slot_background=true draws the static slot from a picture of the empty scene: "
                "pass --policy.background_image=<png> (`slotwm-data empty-scene --out <png>` renders our simulator's)"
            )
        if not Path(path).is_file():
            raise FileNotFoundError(f"--policy.background_image={path}: no such file")
        with Image.open(path) as image:
            pixels = np.array(image.convert("RGB"))
        size = self.config.savi.image_size
        if pixels.shape[:2] != (size, size):
            raise ValueError(
                f"--policy.background_image={path} is {pixels.shape[1]}x{pixels.shape[0]} px; SAVi draws "
                f"{size}x{size} (--policy.savi.image_size); render it with `slotwm-data empty-scene --image-size "
                f"{size} {size}`"
            )
        self.savi.set_background(to_savi_range(frames_from_uint8(pixels)))  # as the frames reach SAVi

    # --- training ---------------------------------------------------------------------------------------------------

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
        if self.config.stage == "savi":
            return self._savi_loss(batch)
        if self.config.stage == "world_model":
            return self._world_model_loss(batch)
        return self._action_decoder_loss(batch)

    def _savi_loss(self, batch):
        video = to_savi_range(batch[self.config.image_key])  # (B, clip_len, 3, H, W)
        # its per-frame reconstruction_loss and position_loss terms, and their sum
        out = self.savi(video, self._given_positions(batch))
        is_pad = batch.get(f"{self.config.image_key}_is_pad")
        loss = _masked_mean(out["frame_loss"], is_pad)
        logs = {"recon_loss": _masked_mean(out["recon_error"], is_pad).item()}
        if "position_error" in out:
            logs["position_loss"] = _masked_mean(out["position_error"], is_pad).item()
        if "tracking_error" in out:
            logs["tracking_loss"] = _masked_mean(out["tracking_error"], is_pad).item()
        return loss, logs

    def _world_model_loss(self, batch):
        slots = batch[self.config.slots_key]  # (B, history + rollout, K, D)
        history_len = self.config.world_model.history
        history, future = slots[:, :history_len], slots[:, history_len:]
        history = make_histories_static(history, self.config.world_model.static_history_fraction)
        predicted = self._imagine(history, batch["task"], future.shape[1])
        per_frame = slot_loss(predicted, future)  # (B, L)
        is_pad = batch.get(f"{self.config.slots_key}_is_pad")
        loss = _masked_mean(per_frame, None if is_pad is None else is_pad[:, history_len:])
        return loss, {"slot_loss": loss.item(), "slot_loss_last_step": per_frame[:, -1].mean().item()}

    def _action_decoder_loss(self, batch):
        imagined = self._imagined_future(batch)
        predicted = self._decode_action(batch[self.config.slots_key], batch["task"], imagined)
        per_sample = behaviour_cloning_loss(predicted, batch[ACTION][:, 0])
        is_pad = batch.get(f"{ACTION}_is_pad")
        loss = _masked_mean(per_sample, None if is_pad is None else is_pad[:, 0])
        return loss, {"action_mse": loss.item()}

    # --- inference --------------------------------------------------------------------------------------------------

    def reset(self):
        self._savi_state: SAViState | None = None
        self._slot_history: list[Tensor] = []

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """One camera frame per env -> (B, 1, action_dim); advances the policy's slot memory by one step."""
        if self.config.stage != "action_decoder":
            raise RuntimeError(
                f"This is a stage {self.config.stage!r} checkpoint: only the action_decoder stage's checkpoint "
                f"can act. Train the remaining stages with --policy.init_from=<this checkpoint>"
            )
        frame = batch[self.config.image_key]
        size = self.config.savi.image_size
        if tuple(frame.shape[-2:]) != (size, size):
            raise ValueError(
                f"This policy's SAVi was trained on {size}x{size} frames, got {tuple(frame.shape[-2:])} from "
                f"{self.config.image_key!r}; render the env at that size "
                f"(--env.observation_height={size} --env.observation_width={size})"
            )
        image = to_savi_range(frame)
        if self._savi_state is None:
            self._savi_state = self.savi.initial_state(frame.shape[0], self._given_positions(batch), image)
        slots, _, self._savi_state = self.savi.step(image, self._savi_state)
        history_len = self.config.world_model.history
        if not self._slot_history:
            self._slot_history = [slots] * history_len
        self._slot_history = self._slot_history[1:] + [slots]
        return self._decode_action(torch.stack(self._slot_history, dim=1), batch["task"])[:, None]

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        return self.predict_action_chunk(batch)[:, 0]

    def _given_positions(self, batch: dict[str, Tensor]) -> Tensor | None:
        """The objects' image positions a conditioned SAVi starts from (the first frame's at inference, every frame's
        in a training clip), for a SAVi that does not find them in the pixels itself; else None."""
        savi = self.config.savi
        if not savi.num_conditioned_slots or savi.first_slots_from_pixels:
            return None
        key = self.config.object_locations_key
        if key not in batch:
            raise ValueError(
                "This policy's SAVi starts from the objects' image positions in the first frame (simulator state), "
                f"but the observation has no {key!r} (it has {sorted(batch)}); evaluate it in an env that returns "
                "them (--env.type=language_table --env.object_locations=true)"
            )
        return batch[key]

    # --- shared -----------------------------------------------------------------------------------------------------

    def _encoder(self) -> FrozenTextEncoder:
        """The text encoder on the policy's device (LeRobot moves the policy's modules, not this attribute)."""
        device = next(self.parameters()).device
        if self.text_encoder.device != device:
            self.text_encoder.to(device)
        return self.text_encoder

    def _embed(self, instructions: list[str]) -> Tensor:
        """The pooled sentence embeddings (B, Dt) the action decoder reads."""
        return self._encoder().encode(list(instructions))

    def _imagine(self, history: Tensor, instructions: list[str], steps: int) -> Tensor:
        """The world model's rollout under the instructions, read as it was trained to (pooled or token states).
        Each instruction is encoded once (the encoder caches it), not at every step of an episode."""
        return self.world_model.rollout_under(history, instructions, self._encoder(), steps)

    def _imagined_future(self, batch: dict[str, Tensor]) -> Tensor | None:
        """The world model's rollout stored in the dataset (`slotwm-data imagine`), cut to num_future steps, or None
        to roll out here. The first batch is checked against a live rollout: stored futures of another world model
        would otherwise train the decoder on inputs it never sees at inference."""
        key, num_future = self.config.imagined_slots_key, self.config.action_decoder.num_future
        if key not in batch or num_future == 0:
            return None
        stored = batch[key][:, -1]  # (B, rollout, K, D): LeRobot reads it over the history window; the current frame's
        if stored.shape[1] < num_future:
            raise ValueError(
                f"The dataset's {key!r} holds {stored.shape[1]} imagined steps, but "
                f"--policy.action_decoder.num_future={num_future}; rerun `slotwm-data imagine` with a world model "
                f"of rollout >= {num_future}"
            )
        imagined = stored[:, :num_future]
        if not self._imagined_future_checked:
            with torch.no_grad():
                history = self._rollout_start(batch[self.config.slots_key])
                live = self._imagine(history, batch["task"], num_future)
            error = (live - imagined).abs().max().item()
            if error > IMAGINED_TOLERANCE * max(1.0, live.abs().max().item()):
                from_current = " --from-current" if self.config.action_decoder.rollout_from_current else ""
                raise ValueError(
                    f"The dataset's {key!r} is not this world model's rollout (largest difference {error:.3g}): "
                    f"make it with `slotwm-data imagine --world-model {self.config.init_from}{from_current}` "
                    f"(--from-current exactly when --policy.action_decoder.rollout_from_current=true)"
                )
            self._imagined_future_checked = True
        return imagined

    def _decode_action(self, history: Tensor, instructions: list[str], imagined: Tensor | None = None) -> Tensor:
        """Slots of the last `history` frames (B, T, K, D) -> action (B, action_dim), through the world model (or
        its stored rollout `imagined`, (B, num_future, K, D))."""
        config = self.config.action_decoder
        frames = [history[:, history.shape[1] - 1 - config.num_past :]]
        if imagined is not None:
            frames.append(imagined)
        elif config.num_future > 0:
            with torch.no_grad():
                frames.append(self._imagine(self._rollout_start(history), instructions, config.num_future))
        text = self._embed(instructions) if config.reads_instruction else None
        return self.action_decoder(torch.cat(frames, dim=1), text)

    def _rollout_start(self, history: Tensor) -> Tensor:
        """The window (B, T, K, D) the world model rolls out from for the decoder: the last frames, or with
        action_decoder.rollout_from_current the current frame repeated over it."""
        if self.config.action_decoder.rollout_from_current:
            return history[:, -1:].expand_as(history)
        return history


def _masked_mean(values: Tensor, is_pad: Tensor | None) -> Tensor:
    """Mean over the entries LeRobot did not pad (windows that run past an episode's end)."""
    if is_pad is None:
        return values.mean()
    valid = (~is_pad).to(values.dtype)
    return (values * valid).sum() / valid.sum().clamp(min=1.0)
