"""Synthetic sensor corruptions of the router's training observations (`--policy.router_corruptions`).

While the router trains alone (`train_router_only=true`, experts frozen), each training sample is corrupted with
probability `router_corruption_prob` by ONE corruption drawn uniformly from `router_corruptions`: every observation
key of that corruption's modality (each camera, for rgb) is corrupted, with one draw of the corruption's parameters
for the whole observation window of the sample; every other key and every other sample is left bitwise as it was.
The router's composed loss then sees the frozen experts' predictions from the corrupted input and learns to give less
weight to the expert whose modality is corrupted.

The batch is already normalised by LeRobot's preprocessor. A corruption in raw units goes back to the sensor's units
(pixels in [0, 1], millimetres) through LeRobot's own (un)normaliser steps and the statistics the preprocessor used,
and maps its result back; the others act on the normalised values (each point-cloud and tactile channel min-max
mapped to [-1, 1] over the demonstrations). docs/robustness.md lists them and how they differ from gym_bimanual's
evaluation perturbations. Every draw comes from torch's global RNG, which `lerobot-train` seeds with `--seed`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from lerobot.configs.types import PolicyFeature
from lerobot.transforms import CoarseDropout, GammaCorrection, GaussianNoise
from lerobot.utils.constants import OBS_STATE
from torch import Tensor
from torchvision.transforms import v2

from .modalities import SENSOR_MODALITIES, modality_of_key
from .normalization import RawUnits

POINT_DROP_FRACTION = (0.3, 0.7)
"""Range of the fraction of a cloud's points dropped by `*_dropout`."""
POINT_JITTER_STD = (0.02, 0.1)
"""Range of the xyz noise standard deviation of `*_jitter`, in normalised units (1 = half the demonstrations' extent
of that axis)."""
POINT_OUTLIER_FRACTION = (0.05, 0.2)
"""Range of the fraction of a cloud's points replaced by outliers in `*_outliers`."""
TACTILE_NOISE_STD = (0.1, 0.3)
"""Range of the noise standard deviation of `tactile_noise`, in normalised units (1 = half a pad's range)."""


def _uniform(low: float, high: float) -> float:
    return float(torch.empty(()).uniform_(low, high))


def _pixels(transform: Callable[[Tensor], Tensor]) -> Callable[[Tensor], Tensor]:
    """One of LeRobot's image transforms on a window of pixels, clamped first to the [0, 1] they expect."""
    return lambda window: transform(window.clamp(0.0, 1.0))


def _drop_points(window: Tensor) -> Tensor:
    """(T, N, C): a random fraction of the points (the same slots over the window) become copies of kept points, so a
    max-pooling point encoder sees a smaller cloud of the same shape."""
    n = window.shape[1]
    keep = max(1, round(n * (1.0 - _uniform(*POINT_DROP_FRACTION))))
    order = torch.randperm(n)
    source = torch.arange(n)
    source[order[keep:]] = order[:keep][torch.randint(keep, (n - keep,))]
    return window[:, source.to(window.device)]


def _jitter_points(window: Tensor) -> Tensor:
    """(T, N, C): Gaussian noise on every point's xyz (its other channels untouched)."""
    jittered = window.clone()
    jittered[..., :3] += _uniform(*POINT_JITTER_STD) * torch.randn_like(window[..., :3])
    return jittered


def _add_outliers(window: Tensor) -> Tensor:
    """(T, N, C): a random fraction of the points (the same slots over the window) replaced by points uniform in
    [-1, 1] on every channel: anywhere in the box the demonstrations' points span, with random colour/features."""
    t, n, c = window.shape
    count = max(1, round(n * _uniform(*POINT_OUTLIER_FRACTION)))
    slots = torch.randperm(n)[:count].to(window.device)
    corrupted = window.clone()
    corrupted[:, slots] = torch.rand(t, count, c, device=window.device, dtype=window.dtype) * 2 - 1
    return corrupted


def _dead_pad(window: Tensor) -> Tensor:
    """(T, H, W, pads) in millimetres: one random pad (the same over the window) reads 0, as free space does."""
    dead = window.clone()
    dead[..., int(torch.randint(window.shape[-1], ()))] = 0.0
    return dead


def _tactile_noise(window: Tensor) -> Tensor:
    """(T, H, W, pads): Gaussian noise added to every taxel of every pad."""
    return window + _uniform(*TACTILE_NOISE_STD) * torch.randn_like(window)


@dataclass(frozen=True)
class Corruption:
    """One named corruption of one modality's observation window."""

    modality: str
    """The sensor modality whose keys it corrupts."""
    raw_units: bool
    """It acts in the sensor's units (through the key's statistics); else on the normalised values."""
    apply: Callable[[Tensor], Tensor]
    """(n_obs_steps, *key shape) -> the corrupted window, same shape."""


CORRUPTIONS = {
    "rgb_coarse_dropout": Corruption("rgb", True, _pixels(CoarseDropout(max_holes=8, max_height_frac=0.15,
                                                                        max_width_frac=0.15, fill_value=0.5))),
    "rgb_gamma": Corruption("rgb", True, _pixels(GammaCorrection(gamma=(0.3, 3.0)))),
    "rgb_affine": Corruption("rgb", True, _pixels(v2.RandomAffine(degrees=10.0, translate=(0.1, 0.1),
                                                                  scale=(0.9, 1.1)))),
    "rgb_noise": Corruption("rgb", True, _pixels(GaussianNoise(std=(10.0, 40.0)))),
    "pointcloud_dropout": Corruption("pointcloud", False, _drop_points),
    "pointcloud_jitter": Corruption("pointcloud", False, _jitter_points),
    "pointcloud_outliers": Corruption("pointcloud", False, _add_outliers),
    "semantic_dropout": Corruption("semantic", False, _drop_points),
    "semantic_jitter": Corruption("semantic", False, _jitter_points),
    "semantic_outliers": Corruption("semantic", False, _add_outliers),
    "tactile_dead_pad": Corruption("tactile", True, _dead_pad),
    "tactile_noise": Corruption("tactile", False, _tactile_noise),
}
"""`router_corruptions` names -> what each does (docs/robustness.md describes each)."""
if not {c.modality for c in CORRUPTIONS.values()} <= set(SENSOR_MODALITIES):
    raise ImportError(f"CORRUPTIONS names modalities outside the sensor modalities {SENSOR_MODALITIES}.")


def keys_by_modality(experts, features: dict[str, PolicyFeature]) -> dict[str, list[str]]:
    """The observation keys the experts (`ExpertSpec`s) read, grouped by sensor modality in `SENSOR_MODALITIES` order
    (a concat expert's keys by their own modality)."""
    keys = sorted({key for spec in experts for key in spec.input_keys})
    grouped = {m: [k for k in keys if modality_of_key(k, features) == m] for m in SENSOR_MODALITIES}
    return {m: ks for m, ks in grouped.items() if ks}


def check_corruptions(names: list[str], readable: list[str], train_router_only: bool) -> None:
    """Raise a ValueError naming the problem and the fix where `router_corruptions` cannot apply: a corruption of a
    modality no expert reads (`readable`: the modalities the experts read), or corruptions without router-only
    training."""
    if not names:
        return
    allowed = [name for name, c in CORRUPTIONS.items() if c.modality in readable]
    unreadable = [name for name in names if CORRUPTIONS[name].modality not in readable]
    if unreadable:
        raise ValueError(
            f"`router_corruptions` names {unreadable}, whose modality no expert reads (the experts read {readable}); "
            f"allowed here: {allowed}."
        )
    if not train_router_only:
        raise ValueError(
            f"`router_corruptions` {names} corrupt the router's training observations, with the experts frozen: set "
            "--policy.train_router_only=true, or --policy.router_corruptions='[]' to train without them."
        )


class BatchCorruptions:
    """The policy's training corruptions: each sample gets at most one of `names` (see the module doc).

    Args:
        names: `router_corruptions`, every one of a modality in `keys`.
        probability: `router_corruption_prob`, the chance a sample is corrupted.
        keys: observation keys per sensor modality (`keys_by_modality`).
        features: the policy's input features.
        norm_map: the policy's `normalization_mapping`.
        stats: the normalisation statistics per key (the processor's, guarded), or None; a raw-unit corruption needs
            its keys' statistics, else it raises when it first applies.
    """

    def __init__(self, names: list[str], probability: float, keys: dict[str, list[str]],
                 features: dict[str, PolicyFeature], norm_map: dict, stats: dict[str, dict] | None):
        self.names = list(names)
        self.probability = probability
        self.keys = {CORRUPTIONS[name].modality: keys[CORRUPTIONS[name].modality] for name in self.names}
        raw_modalities = {CORRUPTIONS[name].modality for name in self.names if CORRUPTIONS[name].raw_units}
        raw_keys = {key for modality in raw_modalities for key in self.keys[modality]}
        known = sorted(key for key in raw_keys if key in (stats or {}))
        self.keys_without_stats = sorted(raw_keys - set(known))
        self.units = RawUnits({k: features[k] for k in known}, norm_map, {k: stats[k] for k in known})

    def __call__(self, batch: dict[str, Tensor]) -> tuple[dict[str, Tensor], list[str | None]]:
        """A copy of `batch` (B, n_obs_steps, ...) with each sample corrupted by at most one corruption, and the name
        applied to each sample (None: left clean)."""
        size = batch[OBS_STATE].shape[0]
        corrupt = (torch.rand(size) < self.probability).tolist()
        picks = torch.randint(len(self.names), (size,)).tolist()
        applied = [self.names[pick] if hit else None for hit, pick in zip(corrupt, picks, strict=True)]
        corrupted = dict(batch)
        for sample, name in enumerate(applied):
            if name is None:
                continue
            corruption = CORRUPTIONS[name]
            for key in self.keys[corruption.modality]:
                if corrupted[key] is batch[key]:
                    corrupted[key] = batch[key].clone()
                corrupted[key][sample] = self._apply(name, key, corrupted[key][sample])
        return corrupted, applied

    def _apply(self, name: str, key: str, window: Tensor) -> Tensor:
        corruption = CORRUPTIONS[name]
        if not corruption.raw_units:
            return corruption.apply(window)
        if key in self.keys_without_stats:
            raise ValueError(
                f"router corruption {name!r} acts in the sensor's units and needs the normalisation statistics of "
                f"{key!r}, which this policy was built without: build it with `dataset_stats` (lerobot-train passes "
                "the dataset's), or drop it from --policy.router_corruptions."
            )
        return self.units.normalised(key, corruption.apply(self.units.raw(key, window)))
