# Importing these registers the `slotwm` policy and the `language_table` env with LeRobot.
import lerobot_slotwm.configuration_slotwm  # noqa: F401
import lerobot_slotwm.env_config  # noqa: F401
