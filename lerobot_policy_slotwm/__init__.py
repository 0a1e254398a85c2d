import lerobot_slotwm  # noqa: F401  (LeRobot imports every `lerobot_policy_*` distribution at start-up; this registers our types)
