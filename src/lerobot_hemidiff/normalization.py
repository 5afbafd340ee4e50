"""The normalisation facts every layer of the policy shares: the guard on the dataset statistics and `RawUnits`.

A leaf module (it imports only numpy, torch and LeRobot), so the configuration, the corruptions, the processor, the
experts and the policy all import it without importing each other.

`guard_stats` floors the statistics before use: a min-max range narrower than `min_range` is widened symmetrically
around its centre and a standard deviation below `min_std` is raised to it, so a dimension that is nearly constant in
the demonstrations (an object quaternion in scripted demos, a joint that never moves) cannot map a small deviation at
run time to a huge input. `RawUnits` maps a normalised observation back to the sensor's units and forth, with
LeRobot's own normaliser and unnormaliser steps.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from lerobot.configs.types import PolicyFeature
from lerobot.processor import NormalizerProcessorStep, TransitionKey, UnnormalizerProcessorStep, create_transition
from torch import Tensor


def guard_stats(
    stats: dict[str, dict[str, Any]] | None, min_range: float, min_std: float
) -> dict[str, dict[str, Any]] | None:
    """A copy of `stats` with min-max ranges widened to >= min_range and std raised to >= min_std."""
    if stats is None:
        return None
    guarded: dict[str, dict[str, Any]] = {}
    for key, feature_stats in stats.items():
        entry = dict(feature_stats)
        if "min" in entry and "max" in entry:
            low = torch.as_tensor(np.asarray(entry["min"]), dtype=torch.float32)
            high = torch.as_tensor(np.asarray(entry["max"]), dtype=torch.float32)
            centre, half = (low + high) / 2, torch.clamp((high - low) / 2, min=min_range / 2)
            entry["min"], entry["max"] = centre - half, centre + half
        if "std" in entry:
            entry["std"] = torch.clamp(torch.as_tensor(np.asarray(entry["std"]), dtype=torch.float32), min=min_std)
        guarded[key] = entry
    return guarded


class RawUnits:
    """Maps observation keys between the policy's normalised units and the sensor's, with LeRobot's normaliser and
    unnormaliser steps over the given statistics (those the preprocessor normalised the batch with)."""

    def __init__(self, features: dict[str, PolicyFeature], norm_map: dict, stats: dict[str, dict]):
        self._normalise = NormalizerProcessorStep(features=features, norm_map=norm_map, stats=stats)
        self._unnormalise = UnnormalizerProcessorStep(features=features, norm_map=norm_map, stats=stats)

    def raw(self, key: str, value: Tensor) -> Tensor:
        return self._unnormalise(create_transition(observation={key: value}))[TransitionKey.OBSERVATION][key]

    def normalised(self, key: str, value: Tensor) -> Tensor:
        return self._normalise(create_transition(observation={key: value}))[TransitionKey.OBSERVATION][key]
