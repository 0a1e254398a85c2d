"""lerobot-slotwm: an object-centric, language-guided world model as a LeRobot policy plugin.

Importing this package registers the `slotwm` policy type and the `language_table` env type with
LeRobot's config registries (LeRobot's plugin discovery imports it through `lerobot_policy_slotwm`).
"""
