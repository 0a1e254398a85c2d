"""Randomly initialised policies at the sizes this project trains, for the speed benchmarks (no checkpoint needed).

- slotwm at the sizes of configs/<preset>/ ("cpu" or "paper"), each stage built from the previous stage's saved
  checkpoint (`--policy.init_from`), as lerobot-train builds them. The paper's T5-base cannot be downloaded here, so
  "paper" gets a randomly initialised encoder of T5-base's widths and depth unless a local folder is given.
- LeRobot's ACT and Diffusion Policy with the flags Table 1 trains them with (`make reproduce`: no pretrained
  backbone, DP with 10 DDIM steps), their features those of our env as Table 1 evaluates them (the frame, the robot
  state and the instruction's embedding as `observation.environment_state`).
"""

import dataclasses
import importlib.util
import json
from dataclasses import dataclass
from pathlib import Path

import draccus
import torch
from lerobot.configs import FeatureType, PolicyFeature, PreTrainedConfig
from lerobot.policies import make_policy

from dataset_tools.empty_scene import write_empty_scene
from lerobot_slotwm.configuration_slotwm import STAGES, SlotWMConfig
from lerobot_slotwm.env_config import LanguageTableEnvConfig
from lerobot_slotwm.modeling_slotwm import SlotWMPolicy
from lerobot_slotwm.nn.action_decoder import ActionDecoderConfig
from lerobot_slotwm.nn.lslotformer import WorldModelConfig
from lerobot_slotwm.nn.savi import SAViConfig
from lerobot_slotwm.pipeline.reproduce import BASELINE_FLAGS
from lerobot_slotwm.quality.latency import EvalPolicy

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
PRESETS = ("cpu", "paper")
BASELINES = tuple(BASELINE_FLAGS)
FRESH = tuple(f"slotwm-{preset}" for preset in PRESETS) + BASELINES
IMAGE_KEY, STATE_KEY, SLOTS_KEY = "observation.images.rgb", "observation.state", "observation.slots"
OBJECT_LOCATIONS_KEY = "observation.object_locations"
ACTION_DIM = 2
INSTRUCTIONS = ["push the red moon to the blue cube", "slide the green star next to the yellow pentagon"]
T5_BASE_SIZES = dict(d_model=768, d_kv=64, d_ff=3072, num_layers=12, num_heads=12)


@dataclass(frozen=True)
class SlotWMSizes:
    savi: SAViConfig
    world_model: WorldModelConfig
    action_decoder: ActionDecoderConfig
    text_encoder: str


def preset_sizes(preset: str) -> SlotWMSizes:
    """The model sizes and text encoder that configs/<preset>/action_decoder.json trains (the defaults where unset)."""
    policy = json.loads((CONFIGS / preset / "action_decoder.json").read_text())["policy"]

    def build(config_class, key):
        fields = policy.get(key, {})
        return config_class(**{name: tuple(v) if isinstance(v, list) else v for name, v in fields.items()})

    return SlotWMSizes(
        savi=build(SAViConfig, "savi"),
        world_model=build(WorldModelConfig, "world_model"),
        action_decoder=build(ActionDecoderConfig, "action_decoder"),
        text_encoder=policy.get("text_encoder", SlotWMConfig.text_encoder),
    )


def config_batch_size(preset: str, stage: str) -> int:
    return json.loads((CONFIGS / preset / f"{stage}.json").read_text())["batch_size"]


def save_t5_base_sized_encoder(folder: Path) -> str:
    """A randomly initialised encoder with T5-base's widths and depth (768-d, 12 layers), and a word tokenizer:
    T5-base's compute and embedding size, other weights and vocabulary."""
    from tokenizers import Tokenizer, models, pre_tokenizers
    from transformers import PreTrainedTokenizerFast, T5Config, T5EncoderModel

    words = sorted({word for text in INSTRUCTIONS for word in text.split()})
    vocab = {token: index for index, token in enumerate(["<pad>", "<unk>", "</s>", *words])}
    backend = Tokenizer(models.WordLevel(vocab, unk_token="<unk>"))
    backend.pre_tokenizer = pre_tokenizers.Whitespace()
    tokenizer = PreTrainedTokenizerFast(
        tokenizer_object=backend, pad_token="<pad>", unk_token="<unk>", eos_token="</s>"
    )
    tokenizer.save_pretrained(folder)
    config = T5Config(vocab_size=len(vocab), pad_token_id=0, eos_token_id=2, decoder_start_token_id=0, **T5_BASE_SIZES)
    T5EncoderModel(config).save_pretrained(folder)
    return str(folder)


def text_encoder_for(preset: str, sizes: SlotWMSizes, workdir: Path, paper_text_encoder: str | None) -> str:
    """configs/cpu's MiniLM resolves offline (a dependency ships it); configs/paper's T5-base does not."""
    if preset == "cpu":
        return sizes.text_encoder
    return paper_text_encoder or save_t5_base_sized_encoder(workdir / "t5_base_sized")


def slotwm_config(stage: str, sizes: SlotWMSizes, text_encoder: str, init_from=None, background_image=None):
    """A stage's config with the features its dataset has: frames (savi) or slots, and the object locations a
    conditioned SAVi starts from."""
    savi = sizes.savi
    if stage == "savi":
        inputs = {IMAGE_KEY: PolicyFeature(type=FeatureType.VISUAL, shape=(3, savi.image_size, savi.image_size))}
    else:
        inputs = {SLOTS_KEY: PolicyFeature(type=FeatureType.STATE, shape=(savi.num_slots, savi.slot_dim))}
    if savi.num_conditioned_slots:
        inputs[OBJECT_LOCATIONS_KEY] = PolicyFeature(type=FeatureType.STATE, shape=(savi.num_conditioned_slots, 2))
    return SlotWMConfig(
        device="cpu",
        stage=stage,
        init_from=None if init_from is None else str(init_from),
        background_image=None if background_image is None else str(background_image),
        text_encoder=text_encoder,
        savi=savi,
        world_model=sizes.world_model,
        action_decoder=sizes.action_decoder,
        input_features=inputs,
        output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(ACTION_DIM,))},
        push_to_hub=False,
    )


def build_slotwm_stages(sizes: SlotWMSizes, text_encoder: str, workdir: Path) -> dict[str, SlotWMPolicy]:
    """Each stage's policy, built from the previous stage's checkpoint saved under `workdir`."""
    policies, init_from, background_image = {}, None, None
    workdir.mkdir(parents=True, exist_ok=True)
    if sizes.savi.static_slot_background:  # the static slot's picture, which the first stage reads
        background_image = workdir / "empty_scene.png"
        write_empty_scene(background_image, sizes.savi.image_size, sizes.savi.image_size)
    for stage in STAGES:
        picture = background_image if stage == "savi" else None
        policies[stage] = SlotWMPolicy(slotwm_config(stage, sizes, text_encoder, init_from, picture))
        init_from = workdir / stage
        policies[stage].save_pretrained(init_from)
    return policies


def with_num_future(sizes: SlotWMSizes, num_future: int) -> SlotWMSizes:
    """The same models with an action decoder that reads `num_future` steps of the world model's rollout."""
    return dataclasses.replace(sizes, action_decoder=dataclasses.replace(sizes.action_decoder, num_future=num_future))


def slotwm_decoders(sizes: SlotWMSizes, text_encoder: str, workdir: Path, num_futures) -> dict[int, SlotWMPolicy]:
    """One action-decoder policy per number of future steps (Table 1's rows), on the same SAVi and world model."""
    build_slotwm_stages(sizes, text_encoder, workdir)
    return {
        num_future: SlotWMPolicy(
            slotwm_config("action_decoder", with_num_future(sizes, num_future), text_encoder, workdir / "world_model")
        )
        for num_future in num_futures
    }


@dataclass
class _PolicyFlags:
    policy: PreTrainedConfig


def baseline(name: str, image_size: int):
    """LeRobot's `name` policy ("act" or "diffusion") with Table 1's flags, features from our env at `image_size`,
    reading the instruction's embedding as Table 1's peers do."""
    flags = [*BASELINE_FLAGS[name], "--policy.device=cpu", "--policy.push_to_hub=false"]
    config = draccus.parse(_PolicyFlags, args=flags).policy
    env_config = LanguageTableEnvConfig(
        observation_height=image_size, observation_width=image_size, instruction_state=True
    )
    return make_policy(config, env_cfg=env_config)


def fresh_candidates(names: list[str], num_futures: list[int], paper_text_encoder, workdir: Path):
    """(name, EvalPolicy) of every fresh policy in `names` (see FRESH): slotwm once per number of future steps (the
    config's where `num_futures` is empty); the baselines at the first slotwm's image size, else 64."""
    slotwm_presets = [name.removeprefix("slotwm-") for name in names if name.startswith("slotwm-")]
    image_size = preset_sizes(slotwm_presets[0]).savi.image_size if slotwm_presets else 64
    callers = []
    for name in names:
        if name in BASELINES:
            callers.append((f"{name} (untrained)", EvalPolicy.untrained(baseline(name, image_size))))
            continue
        preset = name.removeprefix("slotwm-")
        sizes = preset_sizes(preset)
        text_encoder = text_encoder_for(preset, sizes, workdir / preset, paper_text_encoder)
        decoders = slotwm_decoders(
            sizes, text_encoder, workdir / preset, num_futures or [sizes.action_decoder.num_future]
        )
        for num_future, policy in decoders.items():
            steps = f"{num_future} future step{'' if num_future == 1 else 's'}"
            callers.append((f"{name}, {steps} (untrained)", EvalPolicy.untrained(policy)))
    return callers


def add_candidate_arguments(parser) -> None:
    """The flags that pick the policies of a benchmark that acts in the env (trained and/or fresh)."""
    parser.add_argument("--policy", type=Path, action="append", default=[], help="a trained pretrained_model folder")
    parser.add_argument("--fresh", nargs="+", default=[], choices=FRESH, help="randomly initialised policies")
    parser.add_argument(
        "--num-future", type=int, nargs="+", default=[],
        help="--fresh slotwm: one decoder per number of future steps (default: the config's)",
    )  # fmt: skip
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--paper-text-encoder", help="--fresh slotwm-paper: a local T5-base folder (default: random)")
    parser.add_argument("--out", type=Path, help="write every candidate's summary and samples to this JSON file")


def check_candidate_arguments(parser, args, counts: tuple[str, ...] = ()) -> None:
    """parser.error() for candidate flags that cannot work, before any model is built; `counts` names the
    benchmark's own flags (as argparse dests) that must be at least 1, as --threads must."""
    if not args.policy and not args.fresh:
        parser.error("give --policy (one or more) and/or --fresh")
    for path in args.policy:
        if not (path / "config.json").exists():
            parser.error(f"--policy {path} has no config.json: pass a .../pretrained_model folder")
    for flag in ("threads", *counts):
        if getattr(args, flag) < 1:
            parser.error(f"--{flag.replace('_', '-')} must be at least 1, got {getattr(args, flag)}")
    if any(value < 0 for value in args.num_future):
        parser.error(f"--num-future takes numbers >= 0, got {args.num_future}")
    if "diffusion" in args.fresh and importlib.util.find_spec("diffusers") is None:
        parser.error(
            "--fresh diffusion needs the diffusers package (LeRobot's Diffusion Policy): pip install -e '.[bench]'"
        )


def candidates(args, workdir: Path) -> list[tuple[str, EvalPolicy]]:
    """The trained (--policy) and fresh (--fresh) policies that check_candidate_arguments accepted."""
    callers = [(str(path), EvalPolicy.from_pretrained(path)) for path in args.policy]
    return callers + fresh_candidates(args.fresh, args.num_future, args.paper_text_encoder, workdir)


def set_threads(threads: int) -> str:
    torch.set_num_threads(threads)
    return f"torch {torch.__version__}, {torch.get_num_threads()} threads"


def write_summaries(path: Path, summaries: list[dict]) -> None:
    """A benchmark's per-candidate summaries as JSON (--out)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(summaries, indent=1) + "\n")
    print(f"wrote {path}")
