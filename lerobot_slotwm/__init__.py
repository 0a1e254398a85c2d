"""lerobot-slotwm: an object-centric, language-guided world model as a LeRobot policy plugin.

Importing this package registers the `slotwm` policy type and the `language_table` env type with LeRobot's config
registries. LeRobot's plugin discovery imports it (through the `lerobot_policy_slotwm` distribution) whenever a
lerobot command starts.
"""

from lerobot_slotwm.configuration_slotwm import SlotWMConfig
from lerobot_slotwm.env_config import LanguageTableEnvConfig

__all__ = ["LanguageTableEnvConfig", "SlotWMConfig"]
