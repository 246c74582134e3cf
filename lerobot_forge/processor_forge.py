"""Pre/post-processors of the `forge` policy: LeRobot's default pipeline, normalising only the state
and the actions (images stay in [0, 1]; keypoints are pixels, scaled by the image size in the model)."""

from __future__ import annotations

from typing import Any

import torch
from lerobot.processor import NormalizerProcessorStep, PolicyAction, PolicyProcessorPipeline
from lerobot.processor.factory import make_default_policy_processor_steps, make_policy_processor_pipelines
from lerobot.utils.constants import ACTION, OBS_STATE

from .configuration_forge import ForgeConfig


def make_forge_pre_post_processors(
    config: ForgeConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[PolicyProcessorPipeline[dict[str, Any], dict[str, Any]], PolicyProcessorPipeline[PolicyAction, PolicyAction]]:
    s = make_default_policy_processor_steps(config, dataset_stats)
    normalized = {k: v for k, v in {**config.input_features, **config.output_features}.items() if k in (OBS_STATE, ACTION)}
    normalize = NormalizerProcessorStep(features=normalized, norm_map=config.normalization_mapping, stats=dataset_stats)
    return make_policy_processor_pipelines(
        input_steps=[s.rename_observations, s.add_batch_dim, s.to_device, normalize],
        output_steps=[s.unnormalize, s.to_cpu],
    )
