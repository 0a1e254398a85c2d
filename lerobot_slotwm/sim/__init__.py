"""Our PyBullet re-implementation of Google's Language-Table simulator (numpy, pybullet, gymnasium).

Importing this package registers the gymnasium id "LanguageTable-v0"; the env module (and so
PyBullet) is imported only when an env is made. The env truncates its own episodes, so the
registration sets no max_episode_steps.
"""

import gymnasium

ENV_ID = "LanguageTable-v0"

if ENV_ID not in gymnasium.registry:
    gymnasium.register(ENV_ID, entry_point="lerobot_slotwm.sim.env:LanguageTableEnv")
