"""How far a trained policy's actions are from the scripted oracle's, on the oracle's states and on its own.

    python benchmarks/on_policy_action_error.py --out error.json \
        --policy outputs/wm32/train/future_10_instruction/checkpoints/last/pretrained_model [--policy ...]

Behaviour cloning is fitted on the oracle's states (the demos); a policy whose own actions take it elsewhere is then
judged on states it never saw. This measures both, with the oracle (`lerobot_slotwm.sim.oracle`) as the label:

- "oracle drives": the env executes the oracle's action plus Gaussian noise (`--action-noise`, the demos' own noise
  by default: `slotwm-data collect --action-noise`), so the states are the demos' kind; the policy sees every frame
  (its slot memory advances as in an evaluation) and its action is compared with the oracle's.
- "policy drives": the env executes the policy's action, as in lerobot-eval; at every state the oracle says what it
  would do. The success rate is lerobot-eval's for the same seeds.

Each episode is scored until it ends (success or the step cap); the error is the mean squared difference of the
(2,) actions in metres, reported as root mean square in millimetres beside the oracle's own RMS action. Observations
reach `select_action` as in lerobot-eval's rollout (preprocess_observation, the task string, the env's and the
policy's processors). A policy whose error grows far more than another's from the first mode to the second fails by
its own drift, not by fitting the demos worse.
"""

# ruff: noqa: E402 (OMP_WAIT_POLICY must be set before torch is imported)
import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # see bench_policy_latency.py

import argparse
import json
import math
from pathlib import Path

import numpy as np
import torch
from lerobot.configs.policies import PreTrainedConfig
from lerobot.envs.factory import make_env_pre_post_processors
from lerobot.envs.utils import NEW_ROLLOUT_OPTION, preprocess_observation
from lerobot.policies import make_policy, make_pre_post_processors
from lerobot.utils.constants import ACTION
from lerobot.utils.import_utils import register_third_party_plugins
from tqdm import tqdm

from lerobot_slotwm.demo import IMAGE_SIZE
from lerobot_slotwm.env_config import LanguageTableEnvConfig
from lerobot_slotwm.sim.oracle import ScriptedOracle

DRIVERS = ("oracle", "policy")


class LoadedPolicy:
    """A pretrained policy with its processors and the env's, called as lerobot-eval's rollout calls it."""

    def __init__(self, path: Path, env_config: LanguageTableEnvConfig):
        config = PreTrainedConfig.from_pretrained(path)
        config.pretrained_path = path
        self.policy = make_policy(config, env_cfg=env_config).eval()
        self.preprocessor, self.postprocessor = make_pre_post_processors(config, pretrained_path=str(path))
        self.env_preprocessor, self.env_postprocessor = make_env_pre_post_processors(env_config, config)

    @torch.inference_mode()
    def act(self, raw_observation: dict, tasks: list[str]) -> np.ndarray:
        observation = preprocess_observation(raw_observation)
        observation["task"] = tasks
        observation = self.preprocessor(self.env_preprocessor(observation))
        action = self.postprocessor(self.policy.select_action(observation))
        return self.env_postprocessor({ACTION: action})[ACTION].cpu().numpy()


def run_batch(policy: LoadedPolicy, vec_env, seeds: list[int], driver: str, action_noise: float) -> dict:
    """Episodes of `seeds` side by side -> per-episode squared action errors, oracle action norms and success."""
    observation, _ = vec_env.reset(seed=seeds, options={NEW_ROLLOUT_OPTION: True})
    simulators = [env.unwrapped for env in vec_env.envs]
    oracles = [ScriptedOracle(simulator) for simulator in simulators]
    noise = np.random.default_rng(seeds[0])
    policy.policy.reset()
    num_envs = len(seeds)
    done, success = np.zeros(num_envs, bool), np.zeros(num_envs, bool)
    squared_error, oracle_squared, steps = np.zeros(num_envs), np.zeros(num_envs), np.zeros(num_envs, int)
    while not done.all():
        tasks = list(vec_env.call("task_description"))
        policy_action = policy.act(observation, tasks)
        oracle_action = np.stack([oracle.act() for oracle in oracles]).astype(np.float32)
        live = ~done
        squared_error[live] += ((policy_action - oracle_action) ** 2).sum(axis=1)[live]
        oracle_squared[live] += (oracle_action**2).sum(axis=1)[live]
        steps[live] += 1
        if driver == "policy":
            executed = policy_action
        else:
            executed = oracle_action + noise.normal(0.0, action_noise, size=oracle_action.shape).astype(np.float32)
        observation, _, terminated, truncated, info = vec_env.step(executed)
        if "final_info" in info:  # the envs that just ended (SAME_STEP autoreset: they are already reset)
            ended = np.asarray(terminated) | np.asarray(truncated)
            success[ended & live] = np.asarray(info["final_info"]["is_success"])[ended & live]
        done |= np.asarray(terminated) | np.asarray(truncated)
    return {"squared_error": squared_error, "oracle_squared": oracle_squared, "steps": steps, "success": success}


def summarise(batches: list[dict]) -> dict:
    """Pooled over all steps of all episodes: RMS error and RMS oracle action (mm), success rate."""
    total = {key: np.concatenate([batch[key] for batch in batches]) for key in batches[0]}
    steps = total["steps"].sum()
    return {
        "episodes": len(total["steps"]),
        "steps": int(steps),
        "success_rate": float(total["success"].mean()),
        "action_rmse_mm": 1000 * math.sqrt(total["squared_error"].sum() / steps / 2),
        "oracle_action_rms_mm": 1000 * math.sqrt(total["oracle_squared"].sum() / steps / 2),
        "per_episode_mse_mm2": (1e6 * total["squared_error"] / total["steps"] / 2).round(3).tolist(),
        "per_episode_success": total["success"].tolist(),
    }


def measure(path: Path, episodes: int, batch_size: int, seed: int, action_noise: float, env_kwargs: dict) -> dict:
    env_config = LanguageTableEnvConfig(observation_height=IMAGE_SIZE, observation_width=IMAGE_SIZE, **env_kwargs)
    policy = LoadedPolicy(path, env_config)
    vec_env = env_config.create_envs(batch_size)[env_config.type][0]
    result = {"policy": str(path), "env": env_kwargs, "seed": seed, "action_noise": action_noise}
    try:
        for driver in DRIVERS:
            batches = []
            for start in tqdm(range(0, episodes, batch_size), desc=f"{path.parts[-4]}: {driver} drives"):
                seeds = list(range(seed + start, seed + start + batch_size))
                batches.append(run_batch(policy, vec_env, seeds, driver, action_noise))
            result[driver] = summarise(batches)
    finally:
        vec_env.close()
    return result


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", type=Path, action="append", required=True, help="a pretrained_model folder")
    parser.add_argument("--out", type=Path, required=True, help="JSON file to write (one entry per --policy)")
    parser.add_argument("--episodes", type=int, default=50, help="episodes per policy and driver (default: 50)")
    parser.add_argument("--batch-size", type=int, default=10, help="envs side by side (default: 10)")
    parser.add_argument("--seed", type=int, default=1000000, help="first episode's seed, lerobot-eval's --seed")
    parser.add_argument("--action-noise", type=float, default=0.01, help="noise (m) on the oracle's executed actions")
    parser.add_argument("--task", default="block2block", help="--env.task (default: block2block)")
    parser.add_argument("--success-threshold", type=float, default=0.05, help="--env.success_threshold")
    args = parser.parse_args(argv)
    for path in args.policy:
        if not (path / "config.json").exists():
            parser.error(f"--policy {path} has no config.json: pass a .../pretrained_model folder")
    if args.episodes < 1 or args.episodes % args.batch_size:
        parser.error(f"--episodes ({args.episodes}) must be a positive multiple of --batch-size ({args.batch_size})")
    register_third_party_plugins()  # the slotwm policy type, as a lerobot command registers it
    env_kwargs = {"task": args.task, "success_threshold": args.success_threshold}
    results = []
    for path in args.policy:
        results.append(measure(path, args.episodes, args.batch_size, args.seed, args.action_noise, env_kwargs))
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(results, indent=2) + "\n")  # after each policy: a long run keeps what it did
        for driver in DRIVERS:
            row = results[-1][driver]
            print(
                f"{path}: {driver} drives: action RMSE {row['action_rmse_mm']:.2f} mm (oracle's RMS action "
                f"{row['oracle_action_rms_mm']:.2f} mm) over {row['steps']} steps, success {row['success_rate']:.3f}"
            )


if __name__ == "__main__":
    main()
