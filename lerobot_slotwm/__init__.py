"""lerobot-slotwm: an object-centric, language-guided world model as a LeRobot policy plugin.

`configuration_slotwm` registers the `slotwm` policy type and `env_config` the `language_table` env type; LeRobot's
plugin discovery imports both through the `lerobot_policy_slotwm` distribution whenever a lerobot command starts.
This package itself imports nothing, so that simulator worker processes (`lerobot_slotwm.sim`) start without
loading LeRobot and torch.
"""
