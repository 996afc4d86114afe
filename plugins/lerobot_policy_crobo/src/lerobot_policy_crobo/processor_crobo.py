"""Pre / post processors of the crobo policy: lerobot's defaults (rename, batch, device,
normalise; unnormalise, cpu) with the config's normalization_mapping, whose VISUAL is IDENTITY
because crobo's encoder normalises images itself."""

from __future__ import annotations

from typing import Any

import torch
from lerobot.processor import (
    PolicyAction,
    PolicyProcessorPipeline,
    make_default_pre_post_processors,
)

from .configuration_crobo import CroboConfig


def make_crobo_pre_post_processors(
    config: CroboConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """(preprocessor, postprocessor) for `--policy.type=crobo`, found by lerobot's factory by
    name (make_<type>_pre_post_processors in the policy's processor_* module)."""
    return make_default_pre_post_processors(config, dataset_stats)
