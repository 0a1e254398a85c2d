"""`slotwm-quality latency`: milliseconds per `select_action` of trained policies, called as lerobot-eval calls them.

    slotwm-quality latency --policy outputs/recipe/train/no_world_model/checkpoints/last/pretrained_model \\
        --policy outputs/recipe/train/act/checkpoints/last/pretrained_model --out latency.json

Any LeRobot policy checkpoint works (slotwm, ACT, Diffusion Policy). For each, one env (block2block, 4 blocks, at the
policy's image size) is reset and its first observation goes through lerobot-eval's steps (preprocess_observation,
the task, the env's and the policy's processors); then the policy's own `select_action` is timed alone, processors
left out. The policies take turns, one round each at a time, so that a shared machine's load falls on all alike; a
round is whole action chunks. A chunking policy (ACT, Diffusion Policy) runs its model on the first call of a chunk
and pops queued actions on the others: its mean over all calls is its cost per env step, its "model call" the first
calls. slotwm runs its whole model (SAVi's step, the world model's rollout, the decoder) on every call. A warm-up
round pays what is paid once (allocations; slotwm encodes and caches a new instruction).
"""

import math
import statistics
import time
from pathlib import Path

import numpy as np
import torch
from lerobot.configs.policies import PreTrainedConfig
from lerobot.envs.factory import make_env_pre_post_processors
from lerobot.envs.utils import NEW_ROLLOUT_OPTION, preprocess_observation
from lerobot.policies import make_policy, make_pre_post_processors
from lerobot.utils.constants import ACTION, OBS_ENV_STATE

from lerobot_slotwm.env_config import OBJECT_LOCATIONS_FEATURE, LanguageTableEnvConfig


def image_size(config: PreTrainedConfig) -> int:
    """The square camera size a policy was built for: slotwm's SAVi's (its decoder checkpoint reads slots, not
    frames, from its dataset), otherwise its first image feature's."""
    if config.type == "slotwm":
        return config.savi.image_size
    if not config.image_features:
        raise ValueError(f"a {config.type} policy without an image feature cannot act in the language_table env")
    return next(iter(config.image_features.values())).shape[-1]


def env_config_for(config: PreTrainedConfig, **env_kwargs) -> LanguageTableEnvConfig:
    """Our env at the policy's image size, giving it what it reads: the instruction's embedding (LeRobot's policies
    trained with `collect --instruction-state`, by the default encoder) and the object locations (a SAVi started
    from them)."""
    size = image_size(config)
    reads = config.input_features or {}
    inputs = {"instruction_state": OBS_ENV_STATE in reads, "object_locations": OBJECT_LOCATIONS_FEATURE in reads}
    return LanguageTableEnvConfig(observation_height=size, observation_width=size, **{**inputs, **env_kwargs})


class EvalPolicy:
    """A policy with its processors and the env's, called as lerobot-eval's rollout calls it."""

    def __init__(self, policy, env_config: LanguageTableEnvConfig, preprocessor, postprocessor):
        self.policy, self.env_config = policy.eval(), env_config
        self.preprocessor, self.postprocessor = preprocessor, postprocessor
        self.env_preprocessor, self.env_postprocessor = make_env_pre_post_processors(env_config, policy.config)

    @classmethod
    def from_pretrained(cls, path: Path, forget_history: bool = False, **env_kwargs) -> "EvalPolicy":
        """A trained checkpoint (a pretrained_model folder) and its saved processors, in an env at its image size.

        `forget_history`: a slotwm world model rolls out from the current slots alone (`rollout_from_current`)."""
        config = PreTrainedConfig.from_pretrained(path)
        if forget_history:
            if config.type != "slotwm" or config.action_decoder.num_future == 0:
                raise ValueError(f"forgetting the history needs a slotwm policy with a world model; {path} is not one")
            config.action_decoder.rollout_from_current = True
        config.pretrained_path = path
        env_config = env_config_for(config, **env_kwargs)
        processors = make_pre_post_processors(config, pretrained_path=str(path))
        return cls(make_policy(config, env_cfg=env_config), env_config, *processors)

    @classmethod
    def untrained(cls, policy) -> "EvalPolicy":
        """A freshly built policy with new processors (no dataset statistics: its actions are not to be read)."""
        return cls(policy, env_config_for(policy.config), *make_pre_post_processors(policy.config))

    def observe(self, raw_observation: dict, tasks: list[str]) -> dict:
        """The env's raw observation -> the batch `select_action` gets in lerobot-eval's rollout."""
        observation = preprocess_observation(raw_observation)
        observation["task"] = tasks
        return self.preprocessor(self.env_preprocessor(observation))

    @torch.inference_mode()
    def act(self, raw_observation: dict, tasks: list[str]) -> np.ndarray:
        observation = self.observe(raw_observation, tasks)
        action = self.postprocessor(self.policy.select_action(observation))
        return self.env_postprocessor({ACTION: action})[ACTION].cpu().numpy()


class Stopwatch:
    """Wall-clock and process-CPU milliseconds since the last lap. On a shared machine the wall clock counts the
    moments other processes held the cores; the CPU time (all torch threads together) does not."""

    def __init__(self):
        self._wall, self._cpu = time.perf_counter(), time.process_time()

    def lap(self) -> tuple[float, float]:
        wall, cpu = time.perf_counter(), time.process_time()
        lap = ((wall - self._wall) * 1000, (cpu - self._cpu) * 1000)
        self._wall, self._cpu = wall, cpu
        return lap


class LatencyProbe:
    """One policy, its lerobot-eval observation, and the (wall, CPU) milliseconds of each timed call."""

    def __init__(self, name: str, caller: EvalPolicy, seed: int, calls_per_round: int):
        self.name, self.policy = name, caller.policy
        env = caller.env_config.create_envs(1)[caller.env_config.type][0]
        try:  # the first observation of a seeded episode, as lerobot-eval's rollout hands it to `select_action`
            raw, _ = env.reset(seed=[seed], options={NEW_ROLLOUT_OPTION: True})
            self.observation = caller.observe(raw, list(env.call("task_description")))
        finally:
            env.close()
        self.chunk = getattr(self.policy.config, "n_action_steps", 1)  # LeRobot's name for the actions one call yields
        self.calls_per_round = self.chunk * math.ceil(calls_per_round / self.chunk)
        self.samples: list[tuple[float, float]] = []
        self.policy.reset()
        self.run_round(timed=False)

    @torch.inference_mode()
    def run_round(self, timed: bool = True) -> None:
        for _ in range(self.calls_per_round):
            stopwatch = Stopwatch()
            self.policy.select_action(dict(self.observation))
            lap = stopwatch.lap()
            if timed:
                self.samples.append(lap)

    def summary(self) -> dict:
        wall = [sample[0] for sample in self.samples]
        model_calls = wall[:: self.chunk]  # rounds are whole chunks, so every chunk-th call runs the model
        return {
            "policy": self.name,
            "type": self.policy.config.type,
            "chunk": self.chunk,
            "calls": len(wall),
            "wall_ms_mean": statistics.mean(wall),
            "wall_ms_median": statistics.median(wall),
            "wall_ms_max": max(wall),
            "model_call_ms_mean": statistics.mean(model_calls),
            "cpu_ms_mean": statistics.mean(sample[1] for sample in self.samples),
            "wall_ms": wall,
        }


def measure(callers: list[tuple[str, EvalPolicy]], rounds: int, calls_per_round: int, seed: int) -> list[dict]:
    """Every caller's summary, the callers taking turns round by round."""
    probes = [LatencyProbe(name, caller, seed, calls_per_round) for name, caller in callers]
    for round_index in range(rounds):
        for probe in probes:
            probe.run_round()
        print(f"  round {round_index + 1}/{rounds} done", flush=True)
    return [probe.summary() for probe in probes]


def print_table(summaries: list[dict]) -> None:
    reference = summaries[0]["wall_ms_mean"]
    columns = "policy | chunk | calls | mean ms per env step | median | model call | max | CPU mean"
    print(f"\n| {columns} | / {summaries[0]['policy']} |")
    print("|---|---|---|---|---|---|---|---|---|")
    for s in summaries:
        print(
            f"| {s['policy']} | {s['chunk']} | {s['calls']} | {s['wall_ms_mean']:.1f} | {s['wall_ms_median']:.1f} | "
            f"{s['model_call_ms_mean']:.1f} | {s['wall_ms_max']:.1f} | {s['cpu_ms_mean']:.1f} | "
            f"{s['wall_ms_mean'] / reference:.3g}x |"
        )
