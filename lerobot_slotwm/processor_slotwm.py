"""Pre- and post-processing of the slotwm policy: LeRobot's standard steps, nothing of our own.

The step names stay LeRobot's (`rename_observations_processor`, `device_processor`, `normalizer_processor`,
`unnormalizer_processor`) because lerobot-eval and lerobot-train override them by name. What each feature type goes
through is set by `SlotWMConfig.normalization_mapping`: images and slots pass unchanged, actions are standardised.
"""

from typing import Any

import torch
from lerobot.processor import PolicyAction, PolicyProcessorPipeline, make_default_pre_post_processors

from lerobot_slotwm.configuration_slotwm import SlotWMConfig


def make_slotwm_pre_post_processors(
    config: SlotWMConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]], PolicyProcessorPipeline[PolicyAction, PolicyAction]
]:
    return make_default_pre_post_processors(config, dataset_stats, normalizer_device=config.device)
