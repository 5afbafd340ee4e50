"""What an expert modality is: its name, the observation keys it reads and the shape each key must have.

One row of `_TABLE` per modality; every question about a modality (its default keys, the modality of a key, the
shape check, the key an error message expects) is answered from that row.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from lerobot.configs.types import FeatureType, PolicyFeature

__all__ = [
    "DEFAULT_MODALITY_KEYS",
    "MODALITIES",
    "SENSOR_MODALITIES",
    "Modality",
    "check_feature_shape",
    "expected_key",
    "key_modality",
    "modality_keys",
    "modality_of_key",
    "sensor_modalities",
    "table_row",
]


@dataclass(frozen=True)
class Modality:
    """One expert modality: one row of the table."""

    name: str
    sensor: bool
    """Read from a sensor: experts are derived per sensor modality found in the dataset's features."""
    key: str | None = None
    """Its default observation key; None for rgb (every VISUAL feature), state and concat (no key of their own)."""
    visual: bool = False
    """Reads every VISUAL feature (`observation.images.*`)."""
    combines_sensors: bool = False
    """Reads the keys of every sensor modality, each encoded as its own modality's, and zero-fills a missing one
    (the Feature Concat expert)."""
    keeps_all_channels: bool = False
    """A point set whose channels beyond xyz are what it senses: its encoder keeps every channel, so
    `point_channels` must be `all` (semantic point features)."""
    what: str = ""
    """What one key holds, for the shape error (e.g. "Point cloud")."""
    shape: str = ""
    """The shape a key must have, in words."""
    fits: Callable[[tuple[int, ...]], bool] | None = None
    """Whether a key's feature shape fits; None: no shape of its own."""

    @property
    def reads_keys(self) -> bool:
        """Reads observation keys besides `observation.state` (its own, or every sensor's); False for `state`."""
        return self.sensor or self.combines_sensors

    def reads(self, key: str, feature: PolicyFeature) -> bool:
        """Whether the observation `key` belongs to this modality."""
        return feature.type is FeatureType.VISUAL if self.visual else key == self.key


_TABLE = {
    m.name: m
    for m in (
        Modality("rgb", sensor=True, visual=True, what="Image", shape="(3, H, W)",
                 fits=lambda s: len(s) == 3 and s[0] == 3),
        Modality("pointcloud", sensor=True, key="observation.pointcloud", what="Point cloud", shape="(N, 3 + C)",
                 fits=lambda s: len(s) == 2 and s[1] >= 3),
        Modality("semantic", sensor=True, key="observation.semantic", what="Semantic point features",
                 shape="(N, 3 + K) with K >= 1", fits=lambda s: len(s) == 2 and s[1] >= 4, keeps_all_channels=True),
        Modality("tactile", sensor=True, key="observation.tactile", what="Tactile",
                 shape="(H, W, pads) (channels last)", fits=lambda s: len(s) == 3),
        Modality("state", sensor=False),
        Modality("concat", sensor=False, combines_sensors=True),
    )
}

MODALITIES = tuple(_TABLE)
"""Expert modalities: `semantic` is the DINO/semantic point-feature slot, `concat` the Feature Concat baseline."""

SENSOR_MODALITIES = tuple(m.name for m in _TABLE.values() if m.sensor)
"""Modalities read from sensors, in the order experts are derived from the dataset's features."""

DEFAULT_MODALITY_KEYS = {m.name: m.key for m in _TABLE.values() if m.key is not None}
"""Default observation key of each non-image modality (`rgb` reads every VISUAL feature, `observation.images.*`)."""


def table_row(name: str) -> Modality:
    """The table row of the modality `name`; a ValueError naming the known ones for any other name."""
    if name not in _TABLE:
        raise ValueError(f"Unknown modality {name!r}; known: {MODALITIES}.")
    return _TABLE[name]


def modality_keys(modality: str, input_features: dict[str, PolicyFeature] | None) -> list[str]:
    """The observation keys of `input_features` that `modality` reads by default, in feature order (concat: every
    sensor modality's keys, in `SENSOR_MODALITIES` order)."""
    features = input_features or {}
    if _TABLE[modality].combines_sensors:
        return [k for m in SENSOR_MODALITIES for k in modality_keys(m, features)]
    return [k for k, ft in features.items() if _TABLE[modality].reads(k, ft)]


def sensor_modalities(input_features: dict[str, PolicyFeature] | None) -> list[str]:
    """The sensor modalities present in `input_features`, in `SENSOR_MODALITIES` order."""
    return [m for m in SENSOR_MODALITIES if modality_keys(m, input_features)]


def modality_of_key(key: str, features: dict[str, PolicyFeature]) -> str:
    """The sensor modality an observation key belongs to."""
    for modality in SENSOR_MODALITIES:
        if _TABLE[modality].reads(key, features[key]):
            return modality
    raise ValueError(f"Cannot tell the modality of observation key {key!r}; name it in an expert spec.")


def key_modality(modality: str, key: str, features: dict[str, PolicyFeature]) -> str:
    """The sensor modality whose shape and encoder apply to `key` in an expert of `modality`: `modality` itself, or
    for one that combines sensors (concat) the key's own."""
    return modality_of_key(key, features) if _TABLE[modality].combines_sensors else modality


def expected_key(modality: str) -> str:
    """The observation key `modality` reads by default, in words for error messages (e.g. `observation.images.*`)."""
    spec = _TABLE[modality]
    return "observation.images.*" if spec.visual else spec.key or "observation.*"


def check_feature_shape(key: str, feature: PolicyFeature, modality: str) -> None:
    """Raise a ValueError naming `key` when its shape does not fit `modality`."""
    spec, shape = _TABLE[modality], tuple(feature.shape)
    if spec.fits is not None and not spec.fits(shape):
        raise ValueError(f"{spec.what} {key!r} must have shape {spec.shape}, got {shape}.")
