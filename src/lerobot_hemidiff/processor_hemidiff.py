"""Pre/post-processing pipelines of HemiDiff (LeRobot's four standard steps: device, rename, normalizer,
unnormalizer).

Actions and state are min-max normalised to [-1, 1]; images mean-std as lerobot does; point clouds per channel
(xyz and colour/feature channels: the dataset statistics are computed over the last axis, never per point index);
tactile per pad (stored channels last). The statistics are guarded before use (`normalization.guard_stats`, with
`config.normalization_min_range` and `config.normalization_min_std`).
"""

from __future__ import annotations

from typing import Any

import torch
from lerobot.processor import PolicyAction, PolicyProcessorPipeline, make_default_pre_post_processors

from .configuration_hemidiff import HemiDiffConfig
from .normalization import guard_stats


def make_hemidiff_pre_post_processors(
    config: HemiDiffConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """rename -> batch -> device -> normalize; post: unnormalize -> cpu, with guarded statistics."""
    stats = guard_stats(dataset_stats, config.normalization_min_range, config.normalization_min_std)
    return make_default_pre_post_processors(config, stats)
