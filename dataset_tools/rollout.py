"""The worker side of `collect`: one seeded scripted-oracle rollout in our simulator.

Kept free of LeRobot and torch so that simulator worker processes start quickly.
"""

from dataclasses import dataclass

import numpy as np

from .features import ACTION_KEY, EPISODE_SEED_KEY, IMAGE_KEY, OBJECT_LOCATIONS_KEY, STATE_KEY


@dataclass
class OracleEpisode:
    """One oracle rollout: the frames before every step (the final observation has no action)."""

    seed: int
    success: bool
    instruction: str
    images: np.ndarray  # (T, H, W, 3) uint8
    states: np.ndarray  # (T, 4) float32: effector xy, effector target xy
    actions: np.ndarray  # (T, 2) float32
    object_locations: np.ndarray  # (T, num_blocks + 1, 2) float32: blocks then pusher, (row, column) in [0, 1]

    def frames(self) -> list[dict]:
        seed = np.array([self.seed], dtype=np.int64)
        return [
            {
                IMAGE_KEY: self.images[t],
                STATE_KEY: self.states[t],
                ACTION_KEY: self.actions[t],
                OBJECT_LOCATIONS_KEY: self.object_locations[t],
                EPISODE_SEED_KEY: seed,
                "task": self.instruction,
            }
            for t in range(len(self.actions))
        ]


def run_oracle_episode(env, oracle, seed: int, action_noise: float = 0.0) -> OracleEpisode:
    """Reset `env` with `seed` and let the oracle push until success or the step cap.

    With `action_noise` > 0 the env executes the oracle's action plus Gaussian noise of that standard
    deviation (metres, per axis) while the episode records the oracle's own action: the states then
    stray from the oracle's path and the labels show how to come back (noise injection against the
    compounding errors of behaviour cloning, as DART). The noise is drawn from `seed`, so a replay
    with the same seed and noise reproduces the episode.
    """
    observation, info = env.reset(seed=seed)
    oracle.reset()
    noise = np.random.default_rng(seed)
    instruction = env.task_description
    images, states, actions, object_locations = [], [], [], []
    terminated = truncated = False
    while not (terminated or truncated):
        action = np.asarray(oracle.act(), dtype=np.float32)
        images.append(np.array(observation["rgb"], dtype=np.uint8))
        states.append(np.concatenate([observation["effector_translation"], observation["effector_target_translation"]]))
        actions.append(action)
        object_locations.append(observation["object_locations"])
        executed = action + noise.normal(0.0, action_noise, size=2) if action_noise > 0 else action
        observation, _, terminated, truncated, info = env.step(executed)
    return OracleEpisode(
        seed=seed,
        success=bool(info["is_success"]),
        instruction=instruction,
        images=np.stack(images),
        states=np.stack(states).astype(np.float32),
        actions=np.stack(actions),
        object_locations=np.stack(object_locations).astype(np.float32),
    )


# One simulator per worker process, built once by `init_simulator`.
_simulator: dict = {}


def init_simulator(
    task: str, blocks: str, image_size: tuple[int, int], max_steps: int, action_noise: float = 0.0
) -> None:
    # Imported here so that `slotwm-data convert` does not need PyBullet.
    from lerobot_slotwm.sim.env import LanguageTableEnv
    from lerobot_slotwm.sim.oracle import ScriptedOracle

    env = LanguageTableEnv(
        task=task,
        blocks=blocks,
        render_height=image_size[0],
        render_width=image_size[1],
        max_episode_steps=max_steps,
    )
    _simulator.update(env=env, oracle=ScriptedOracle(env), action_noise=action_noise)


def run_attempt(seed: int) -> OracleEpisode:
    return run_oracle_episode(_simulator["env"], _simulator["oracle"], seed, _simulator["action_noise"])
