"""`--env.type=language_table`: the LeRobot face of our PyBullet Language-Table simulator (`lerobot_slotwm.sim`).

    lerobot-eval --policy.path=... --env.type=language_table --env.task=block2block --env.blocks=4 \
        --env.success_threshold=0.075 --eval.n_episodes=200 --eval.batch_size=8

LeRobot sees the env through `pixels={"rgb": HWC uint8}` and `agent_pos` (effector xy + effector target xy), which
its `preprocess_observation` turns into `observation.images.rgb` and `observation.state`: what a real robot's camera
and encoders give. With `--env.object_locations=true` it also returns simulator state, `object_locations` (where
each block and the pusher are in the image), passed on as `observation.object_locations`, for a SAVi conditioned on
given positions (`--policy.savi.first_slots_from_pixels=false`); such a policy cannot run outside this simulator. The
simulator's other keys (the original's `rgb`, `instruction`, ...) are filtered out here: LeRobot would otherwise pass
them on to the policy as float tensors. The instruction reaches the policy as the `task` string (lerobot-eval
reads `task_description`), and with `--env.instruction_state=true` also as `environment_state`, its frozen sentence
embedding by `--env.text_encoder` (lerobot_slotwm/instruction_state.py), which LeRobot maps to
`observation.environment_state`: the vector LeRobot's ACT and Diffusion Policy read, the same that
`slotwm-data collect --instruction-state` writes. The embedding is computed here, in a wrapper around the
simulator, which itself stays free of torch.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Literal

import gymnasium as gym
import numpy as np
from gymnasium.wrappers import FilterObservation
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_IMAGES, OBS_STATE, OBS_STR

from lerobot_slotwm.instruction_state import DEFAULT_INSTRUCTION_ENCODER, ENV_STATE_KEY, instruction_states
from lerobot_slotwm.sim.blocks import BLOCK_SETS
from lerobot_slotwm.sim.env import LanguageTableEnv
from lerobot_slotwm.sim.tasks import FAMILIES

LEROBOT_OBSERVATION_KEYS = ("pixels", "agent_pos")
OBJECT_LOCATIONS = "object_locations"
OBJECT_LOCATIONS_FEATURE = f"{OBS_STR}.{OBJECT_LOCATIONS}"
# LeRobot's policies whose models read only observation.state, observation.environment_state and the images: trained
# on our demos, their config lists the demos' object locations among its inputs, but nothing reads them.
STANDARD_INPUT_POLICIES = ("act", "diffusion")
TEXT_ENCODER_FLAG = "--env.text_encoder"
# --env.task's choices as a type: lerobot's parser (draccus) then refuses another value with argparse's one-line
# "invalid choice" error, before any traceback. Not --env.blocks: draccus reads its value "4" as a number first, and
# a number is none of the choices' strings.
TaskFamily = Literal[FAMILIES]


class InstructionState(gym.ObservationWrapper):
    """Adds `environment_state`: the current episode's instruction embedded by `text_encoder`."""

    def __init__(self, env: LanguageTableEnv, text_encoder: str):
        super().__init__(env)
        self._states = instruction_states(text_encoder, TEXT_ENCODER_FLAG)
        vector = gym.spaces.Box(-np.inf, np.inf, (self._states.dim,), dtype=np.float32)
        self.observation_space = gym.spaces.Dict({**env.observation_space.spaces, ENV_STATE_KEY: vector})

    def observation(self, observation: dict) -> dict:
        return {**observation, ENV_STATE_KEY: self._states(self.env.unwrapped.task_description)}


def make_language_table_env(text_encoder: str | None = None, object_locations: bool = False, **gym_kwargs) -> gym.Env:
    """Build one env as LeRobot sees it. A module-level function, so that AsyncVectorEnv's forkserver workers can
    unpickle it: the worker imports this module (and so our simulator) itself, no gym registry needed, and loads
    the `text_encoder` (if any) by its name."""
    env = LanguageTableEnv(**gym_kwargs)
    keys = [*LEROBOT_OBSERVATION_KEYS, *([OBJECT_LOCATIONS] if object_locations else [])]
    if text_encoder is not None:
        env, keys = InstructionState(env, text_encoder), [*keys, ENV_STATE_KEY]
    return FilterObservation(env, filter_keys=keys)


@EnvConfig.register_subclass("language_table")
@dataclass
class LanguageTableEnvConfig(EnvConfig):
    """Language-Table in our PyBullet simulator.

    task: the task family (block2block is the paper's training task; block2pole, block2absolute and
        block2blockrelative its unseen tasks T1-T3; block2relative and separate are Language-Table's others).
    blocks: the block set: "4" (the paper's seen blocks), "4-unseen" (two colour-shape pairs swapped), "8".
    success_threshold: distance in metres under which block2block / block2pole count as solved (the paper reports
        0.05, 0.075 and 0.1). The other families keep the thresholds of the original simulator.
    instruction_state: also observe `environment_state` (LeRobot: `observation.environment_state`), the
        instruction's frozen sentence embedding by `text_encoder` (the mean of its last hidden states over the
        tokens, float32 of the encoder's width) and nothing else: what `slotwm-data collect --instruction-state`
        writes, for LeRobot's ACT and Diffusion Policy.
    text_encoder: hub name or local folder of that encoder; loaded when the config is made, so a bad one fails
        before any env starts.
    object_locations: also observe `object_locations` (LeRobot: `observation.object_locations`), each block's and
        the pusher's (row, column) in the image read from the simulator: simulator state, for a SAVi conditioned on
        given positions. Off by default: the policy then sees what a real robot has.
    """

    task: TaskFamily = "block2block"
    blocks: str = "4"
    success_threshold: float = 0.05
    fps: int = 10
    episode_length: int = 200
    observation_height: int = 180
    observation_width: int = 320
    render_mode: str = "rgb_array"
    instruction_state: bool = False
    text_encoder: str = DEFAULT_INSTRUCTION_ENCODER
    object_locations: bool = False
    features: dict[str, PolicyFeature] = field(
        default_factory=lambda: {ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(2,))}
    )
    features_map: dict[str, str] = field(
        default_factory=lambda: {
            ACTION: ACTION,
            "agent_pos": OBS_STATE,
            "pixels/rgb": f"{OBS_IMAGES}.rgb",
        }
    )

    def __post_init__(self):
        if self.task not in FAMILIES:
            raise ValueError(
                f"--env.task={self.task!r} is not a Language-Table task family; choose one of {list(FAMILIES)}"
            )
        if self.blocks not in BLOCK_SETS:
            raise ValueError(f"--env.blocks={self.blocks!r} is not a block set; choose one of {list(BLOCK_SETS)}")
        if self.fps != 10:
            raise ValueError(
                f"--env.fps={self.fps}: the simulator is controlled at 10 Hz (24 physics sub-steps per step)"
            )
        self.features["agent_pos"] = PolicyFeature(type=FeatureType.STATE, shape=(4,))
        if self.object_locations:
            self.features[OBJECT_LOCATIONS] = PolicyFeature(
                type=FeatureType.STATE, shape=(len(BLOCK_SETS[self.blocks]) + 1, 2)
            )
            self.features_map[OBJECT_LOCATIONS] = OBJECT_LOCATIONS_FEATURE
        self.features["pixels/rgb"] = PolicyFeature(
            type=FeatureType.VISUAL, shape=(self.observation_height, self.observation_width, 3)
        )
        if self.instruction_state:
            dim = instruction_states(self.text_encoder, TEXT_ENCODER_FLAG).dim
            self.features[ENV_STATE_KEY] = PolicyFeature(type=FeatureType.ENV, shape=(dim,))
            self.features_map[ENV_STATE_KEY] = OBS_ENV_STATE

    def check_policy_inputs(self, policy_input_features: dict[str, PolicyFeature], policy_type: str = "") -> None:
        """Refuse a policy whose `observation.environment_state` or `observation.object_locations` this env does not
        give it, or not at its length (the policy would otherwise fail at its first step with a bare shape error)."""
        reads_locations = (
            policy_type not in STANDARD_INPUT_POLICIES and OBJECT_LOCATIONS_FEATURE in policy_input_features
        )
        if reads_locations and not self.object_locations:
            raise ValueError(
                f"The policy reads {OBJECT_LOCATIONS_FEATURE} (simulator state: where the blocks and the pusher are); "
                "pass --env.object_locations=true to evaluate it in our simulator (no real robot gives it)"
            )
        wanted = policy_input_features.get(OBS_ENV_STATE)
        if wanted is None:
            return
        if not self.instruction_state:
            raise ValueError(
                f"The policy reads {OBS_ENV_STATE} of length {wanted.shape[0]}; pass --env.instruction_state=true "
                f"and the {TEXT_ENCODER_FLAG} its training data was written with."
            )
        given = self.features[ENV_STATE_KEY].shape
        if tuple(wanted.shape) != tuple(given):
            raise ValueError(
                f"The policy was trained on {OBS_ENV_STATE} of length {wanted.shape[0]}, but "
                f"{TEXT_ENCODER_FLAG}={self.text_encoder!r} gives length {given[0]}; pass the text encoder its "
                f"training data was written with."
            )

    def get_env_processors(self):
        """LeRobot's (identity) processors, once the checkpoint of `--policy.path` (read from the command line, as
        LeRobot's own eval config does) passed `check_policy_inputs`."""
        from lerobot.configs import parser
        from lerobot.configs.policies import PreTrainedConfig

        policy_path = parser.get_path_arg("policy")
        if policy_path:
            policy = PreTrainedConfig.from_pretrained(policy_path)
            self.check_policy_inputs(policy.input_features, policy.type)
        return super().get_env_processors()

    @property
    def gym_kwargs(self) -> dict:
        return {
            "task": self.task,
            "blocks": self.blocks,
            "render_height": self.observation_height,
            "render_width": self.observation_width,
            "max_episode_steps": self.episode_length,
            "success_threshold": self.success_threshold,
            "render_mode": self.render_mode,
        }

    def create_envs(self, n_envs: int, use_async_envs: bool = False) -> dict[str, dict[int, gym.vector.VectorEnv]]:
        """Like LeRobot's default, but with our own picklable constructor instead of a gym id (see above)."""
        text_encoder = self.text_encoder if self.instruction_state else None
        make_one = functools.partial(
            make_language_table_env, text_encoder=text_encoder, object_locations=self.object_locations,
            **self.gym_kwargs,
        )  # fmt: skip
        autoreset = {"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP}
        if use_async_envs and n_envs > 1:
            vec = gym.vector.AsyncVectorEnv([make_one] * n_envs, context="forkserver", **autoreset)
        else:
            vec = gym.vector.SyncVectorEnv([make_one] * n_envs, **autoreset)
        return {self.type: {0: vec}}
