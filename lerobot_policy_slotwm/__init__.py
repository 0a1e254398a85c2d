import lerobot_slotwm.configuration_slotwm, lerobot_slotwm.env_config  # noqa: E401, F401  (registers slotwm and language_table with LeRobot)
