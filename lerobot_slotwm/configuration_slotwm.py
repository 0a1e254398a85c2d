"""`--policy.type=slotwm`: the object-centric, language-guided world model policy of the paper.

One policy, trained in three stages, each a separate `lerobot-train` run whose checkpoint seeds the next:

    --policy.stage=savi            SAVi on clips of camera frames (reconstruction loss)
    --policy.stage=world_model     LSlotFormer on a slots dataset (made by `slotwm-data extract-slots`), SAVi frozen
    --policy.stage=action_decoder  the action decoder on the same slots dataset, SAVi and world model frozen

`--policy.init_from=<checkpoint of the previous stage>` (a `pretrained_model` folder or a hub id) carries the trained
modules over. The last checkpoint holds all three models and is the policy `lerobot-eval` runs.

Every size and ablation of the paper is a field of the nested configs (`--policy.savi.num_slots=6`,
`--policy.world_model.num_layers=8`, `--policy.action_decoder.grouping=slot`, ...); the defaults are the paper's.
"""

from dataclasses import dataclass, field

from lerobot.configs import FeatureType, NormalizationMode, PolicyFeature, PreTrainedConfig
from lerobot.optim.optimizers import AdamConfig
from lerobot.optim.schedulers import CosineDecayWithWarmupSchedulerConfig

from lerobot_slotwm.nn.action_decoder import ActionDecoderConfig
from lerobot_slotwm.nn.lslotformer import WorldModelConfig
from lerobot_slotwm.nn.savi import SAViConfig
from lerobot_slotwm.nn.text_encoder import DEFAULT_TEXT_ENCODER

STAGES = ("savi", "world_model", "action_decoder")

# The paper's Table 7 (Adam, cosine schedule with linear warm-up). The gradient-norm clip of SAVi is SlotFormer's;
# the paper gives none for the other two stages, 1.0 is our choice.
STAGE_OPTIMIZATION = {
    "savi": {"lr": 5e-5, "warmup_fraction": 0.025, "grad_clip_norm": 0.05},
    "world_model": {"lr": 2e-4, "warmup_fraction": 0.05, "grad_clip_norm": 1.0},
    "action_decoder": {"lr": 1e-4, "warmup_fraction": 0.05, "grad_clip_norm": 1.0},
}
# LeRobot's cosine scheduler shrinks warm-up and decay proportionally to the run's --steps when they exceed it,
# so a schedule this long becomes "warm-up for warmup_fraction of the run, then cosine to the end".
_SCHEDULE_LENGTH = 10_000_000


@PreTrainedConfig.register_subclass("slotwm")
@dataclass
class SlotWMConfig(PreTrainedConfig):
    """Configuration of the slot world model policy.

    Args:
        stage: which of the three models this run trains ("savi", "world_model", "action_decoder").
        init_from: checkpoint of the previous stage (folder or hub id). Required for world_model and
            action_decoder; ignored when the policy is loaded with `from_pretrained` (the weights come from there).
            For the savi stage, optional: a SAVi checkpoint to fine-tune (e.g. on longer clips, `savi.clip_len`).
        image_key: the camera feature SAVi reads (dataset and env).
        slots_key: the per-frame slots feature of a slots dataset (K x D float32).
        imagined_slots_key: the frozen world model's rollout from each frame, (rollout, K, D), that `slotwm-data
            imagine` adds to a slots dataset; when a batch has it, the action-decoder stage reads the current frame's
            instead of rolling the world model out at every step (same values, checked on the first batch). Not a
            policy input: the env has no such observation.
        object_locations_key: the per-frame image positions of the blocks and the pusher ((row, column) in [0, 1],
            one row per object) that a conditioned SAVi (`--policy.savi.num_conditioned_slots`) starts from unless it
            finds them in the pixels (`--policy.savi.first_slots_from_pixels`): simulator state, which `slotwm-data
            collect` records and our env returns with `--env.object_locations=true`; Google's recordings lack it.
        text_encoder: Hugging Face sentence encoder by name or local folder (frozen; not stored in checkpoints).
        background_image: a PNG of the empty scene at SAVi's image size (`slotwm-data background` estimates it from
            a dataset's frames, `slotwm-data empty-scene` renders our simulator's), the picture
            the static slot of a SAVi with `savi.static_slot_background` draws. Read when that SAVi trains from
            scratch; its checkpoints keep the picture, so stages and fine-tunes from them leave this out.
        savi, world_model, action_decoder: the three models' sizes and variants.
        optimizer_lr, optimizer_grad_clip_norm, scheduler_warmup_fraction: override the current stage's values of
            the paper's Table 7 (None keeps them).
    """

    stage: str = "savi"
    init_from: str | None = None
    image_key: str = "observation.images.rgb"
    slots_key: str = "observation.slots"
    imagined_slots_key: str = "observation.imagined_slots"
    object_locations_key: str = "observation.object_locations"
    text_encoder: str = DEFAULT_TEXT_ENCODER
    background_image: str | None = None

    savi: SAViConfig = field(default_factory=SAViConfig)
    world_model: WorldModelConfig = field(default_factory=WorldModelConfig)
    action_decoder: ActionDecoderConfig = field(default_factory=ActionDecoderConfig)

    # Images go to SAVi as they are ([0, 1] -> [-1, 1] inside the model) and slots, which LeRobot files with the object
    # locations under STATE, are not rescaled: the world model must see at inference exactly what SAVi produces.
    # Actions are standardised.
    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.IDENTITY,
            "STATE": NormalizationMode.IDENTITY,
            "ACTION": NormalizationMode.MEAN_STD,
        }
    )

    optimizer_lr: float | None = None
    optimizer_grad_clip_norm: float | None = None
    scheduler_warmup_fraction: float | None = None

    def validate(self) -> None:
        """Check every option, the models' own included. Not in __post_init__: draccus, LeRobot's parser, replaces an
        error raised there with "Couldn't instantiate class SlotWMConfig", all that lerobot-train would print. So
        lerobot-train runs this through `get_optimizer_preset` (before it loads the dataset), and a policy through
        `validate_features`."""
        for name in ("savi", "world_model", "action_decoder"):
            try:
                getattr(self, name).validate()
            except ValueError as error:
                raise ValueError(f"--policy.{name}: {error}") from error
        if self.stage not in STAGES:
            raise ValueError(f"--policy.stage={self.stage!r} is not a stage; choose one of {list(STAGES)}")
        if self.background_image is not None and not self.savi.static_slot_background:
            raise ValueError(
                "--policy.background_image is the picture of --policy.savi.static_slot_background=true; "
                "set that too, or leave the image out"
            )
        if self.action_decoder.num_past >= self.world_model.history:
            raise ValueError(
                f"--policy.action_decoder.num_past={self.action_decoder.num_past} must be smaller than "
                f"--policy.world_model.history={self.world_model.history} (the past frames come from the same window)"
            )

    # --- what each stage reads from the dataset -------------------------------------------------------------------

    @property
    def observation_delta_indices(self) -> list[int]:
        if self.stage == "savi":
            return list(range(self.savi.clip_len))
        history = list(range(1 - self.world_model.history, 1))
        if self.stage == "world_model":
            return history + list(range(1, self.world_model.rollout + 1))
        return history

    @property
    def action_delta_indices(self) -> list[int] | None:
        return [0] if self.stage == "action_decoder" else None

    @property
    def reward_delta_indices(self) -> None:
        return None

    # --- optimisation ---------------------------------------------------------------------------------------------

    def _stage_value(self, name: str, override: float | None) -> float:
        return STAGE_OPTIMIZATION[self.stage][name] if override is None else override

    def get_optimizer_preset(self) -> AdamConfig:
        self.validate()  # lerobot-train's first call into the parsed config
        return AdamConfig(
            lr=self._stage_value("lr", self.optimizer_lr),
            grad_clip_norm=self._stage_value("grad_clip_norm", self.optimizer_grad_clip_norm),
        )

    def get_scheduler_preset(self) -> CosineDecayWithWarmupSchedulerConfig:
        lr = self._stage_value("lr", self.optimizer_lr)
        warmup = self._stage_value("warmup_fraction", self.scheduler_warmup_fraction)
        return CosineDecayWithWarmupSchedulerConfig(
            num_warmup_steps=int(warmup * _SCHEDULE_LENGTH),
            num_decay_steps=_SCHEDULE_LENGTH,
            peak_lr=lr,
            decay_lr=0.0,
        )

    # --- features ---------------------------------------------------------------------------------------------------

    @property
    def reads_object_locations(self) -> bool:
        """Whether SAVi starts from given object positions (simulator state), not from the first frame's pixels."""
        return bool(self.savi.num_conditioned_slots) and not self.savi.first_slots_from_pixels

    @property
    def image_shape(self) -> tuple[int, int, int]:
        return (3, self.savi.image_size, self.savi.image_size)

    @property
    def slots_shape(self) -> tuple[int, int]:
        return (self.savi.num_slots, self.savi.slot_dim)

    def validate_features(self) -> None:
        """Check the dataset has what this stage trains on, and declare the inputs the final policy reads.

        The slots datasets of stages 2 and 3 hold no images, yet the checkpoint must accept the env's camera: the image
        feature is added to the inputs so that lerobot-eval hands it over.
        """
        self.validate()
        features = self.input_features or {}
        if self.stage == "savi":
            image = features.get(self.image_key)
            if image is None:
                raise ValueError(
                    f"--policy.stage=savi trains on camera frames, but the dataset has no {self.image_key!r} "
                    f"(it has {sorted(features)}); set --policy.image_key to its camera feature"
                )
            if tuple(image.shape) != self.image_shape:
                size = self.savi.image_size
                raise ValueError(
                    f"SAVi is built for {size}x{size} frames (--policy.savi.image_size={size}), but the dataset's "
                    f"{self.image_key!r} is {tuple(image.shape)} (C, H, W). Make the dataset at that size "
                    f"(`slotwm-data collect/convert --image-size {size} {size}`) or set --policy.savi.image_size"
                )
        else:
            slots = features.get(self.slots_key)
            if slots is None:
                raise ValueError(
                    f"--policy.stage={self.stage} trains on slots, but the dataset has no {self.slots_key!r} "
                    f"(it has {sorted(features)}). Make a slots dataset from the SAVi checkpoint first: "
                    f"`slotwm-data extract-slots --savi <savi checkpoint> --dataset-root <images dataset> --root <out>`"
                )
            if tuple(slots.shape) != self.slots_shape:
                raise ValueError(
                    f"The dataset's {self.slots_key!r} is {tuple(slots.shape)}, but this policy's SAVi makes "
                    f"{self.slots_shape} (num_slots, slot_dim): "
                    "extract the slots with the SAVi given in --policy.init_from"
                )
            self.input_features = {
                **{key: feature for key, feature in features.items() if key != self.imagined_slots_key},
                self.image_key: PolicyFeature(type=FeatureType.VISUAL, shape=self.image_shape),
            }
        num_conditioned = self.savi.num_conditioned_slots
        # The policy declares only what it reads: a dataset's other features (the robot state, an instruction
        # embedding for LeRobot's policies, the simulator's object locations for a SAVi that reads pixels only) would
        # otherwise make lerobot-eval ask the env (or a robot) for them.
        read = {self.image_key, self.slots_key, *([self.object_locations_key] if self.reads_object_locations else [])}
        self.input_features = {key: feature for key, feature in (self.input_features or {}).items() if key in read}
        if self.reads_object_locations:
            positions = features.get(self.object_locations_key)
            if positions is None:
                raise ValueError(
                    f"--policy.savi.num_conditioned_slots={num_conditioned} starts SAVi from the objects' image "
                    f"positions, but the dataset has no {self.object_locations_key!r} "
                    "(only `slotwm-data collect` records it); for datasets without it, find them in the first frame "
                    "(--policy.savi.first_slots_from_pixels=true) or use --policy.savi.num_conditioned_slots=0"
                )
            if tuple(positions.shape) != (num_conditioned, 2):
                raise ValueError(
                    f"The dataset's {self.object_locations_key!r} is {tuple(positions.shape)} (objects, 2), but "
                    f"--policy.savi.num_conditioned_slots={num_conditioned}: "
                    "set it to the number of objects (blocks + 1 for the pusher)"
                )
        if self.output_features and "action" not in self.output_features:
            raise ValueError(f"The dataset has no 'action' feature (outputs: {sorted(self.output_features)})")
