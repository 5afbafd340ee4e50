"""Per-expert observation conditioning: modality encoders + proprioception over the observation window.

An expert reads its observation keys and `observation.state` for `n_obs_steps` steps and produces one global
conditioning vector (B, output_dim) for its U-Net (FiLM), as in Diffusion Policy. It also says, per sample, whether its
modality is available: a key missing from the batch or holding non-finite values makes the expert unavailable (the
router then gives it weight 0). A Feature Concat expert (modality `concat`) instead zero-fills a missing or non-finite
sub-modality, since it has no other expert to fall back on.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from lerobot.utils.constants import OBS_STATE
from torch import Tensor, nn

from ..configuration_hemidiff import ExpertSpec, HemiDiffConfig
from ..encoders import PointCloudEncoder, RgbEncoder, TactileEncoder
from ..modalities import SENSOR_MODALITIES, modality_of_key


@dataclass(frozen=True)
class EncoderKind:
    """How a sensor modality is encoded: `build(shape of one key, number of keys, spec)` makes the encoder."""

    build: Callable[[tuple[int, ...], int, ExpertSpec], nn.Module]
    stacks_keys: bool = False
    """One encoder reads all the expert's keys of the modality, stacked in dim 1 (cameras); else one per key."""


def _rgb_encoder(shape: tuple[int, ...], num_keys: int, spec: ExpertSpec) -> nn.Module:
    return RgbEncoder(
        image_shape=shape,
        num_cameras=num_keys,
        feature_dim=spec.feature_dim,
        crop_shape=tuple(spec.crop_shape) if spec.crop_shape else None,
        crop_is_random=spec.crop_is_random,
        backbone=spec.vision_backbone,
        pretrained_weights=spec.pretrained_backbone_weights,
        use_group_norm=spec.use_group_norm,
        spatial_softmax_num_keypoints=spec.spatial_softmax_num_keypoints,
        share_camera_encoder=spec.share_camera_encoder,
    )


def _point_encoder(shape: tuple[int, ...], num_keys: int, spec: ExpertSpec) -> nn.Module:
    hidden_dims = tuple(spec.point_hidden_dims)
    return PointCloudEncoder(in_channels=shape[1], feature_dim=spec.feature_dim, hidden_dims=hidden_dims)


def _tactile_encoder(shape: tuple[int, ...], num_keys: int, spec: ExpertSpec) -> nn.Module:
    return TactileEncoder(pad_shape=shape, feature_dim=spec.feature_dim, channels=tuple(spec.tactile_channels))


ENCODERS = {
    "rgb": EncoderKind(_rgb_encoder, stacks_keys=True),
    "pointcloud": EncoderKind(_point_encoder),
    "semantic": EncoderKind(_point_encoder),
    "tactile": EncoderKind(_tactile_encoder),
}
"""The encoder of each sensor modality (`state` reads no key; `concat` encodes each key by its own modality)."""
if set(ENCODERS) != set(SENSOR_MODALITIES):
    raise ImportError(f"ENCODERS covers {sorted(ENCODERS)}, not the sensor modalities {sorted(SENSOR_MODALITIES)}.")


class ConditionEncoder(nn.Module):
    """Encodes one expert's inputs into (B, n_obs_steps * (features + state_dim))."""

    def __init__(self, spec: ExpertSpec, config: HemiDiffConfig):
        super().__init__()
        features = config.input_features
        self.zero_fill = spec.modality == "concat"
        self.n_obs_steps = config.n_obs_steps
        groups: dict[str, list[str]] = {}
        self.group_modality: dict[str, str] = {}
        for key in spec.input_keys:
            modality = modality_of_key(key, features) if self.zero_fill else spec.modality
            group = modality if ENCODERS[modality].stacks_keys else key
            groups.setdefault(group, []).append(key)
            self.group_modality[group] = modality
        self.group_keys = groups
        self.key_shapes = {k: tuple(features[k].shape) for k in spec.input_keys}
        self.encoders = nn.ModuleDict({
            g.replace(".", "_"): ENCODERS[self.group_modality[g]].build(self.key_shapes[keys[0]], len(keys), spec)
            for g, keys in groups.items()
        })
        state_dim = config.robot_state_feature.shape[0]
        step_dim = state_dim + sum(enc.output_dim for enc in self.encoders.values())
        self.output_dim = step_dim * self.n_obs_steps
        self.input_keys = list(spec.input_keys)

    def availability(self, batch: dict[str, Tensor], batch_size: int, device: torch.device) -> Tensor:
        """(B,) bool: the expert's modality is present and finite for that sample (always True for concat)."""
        available = torch.ones(batch_size, dtype=torch.bool, device=device)
        if self.zero_fill:
            return available
        for key in self.input_keys:
            if key not in batch:
                return torch.zeros_like(available)
            available &= torch.isfinite(batch[key]).flatten(1).all(dim=1)
        return available

    def _input(self, batch: dict[str, Tensor], key: str, batch_size: int, device: torch.device) -> Tensor:
        """(B * n_obs_steps, *shape) with non-finite values (and, for concat, missing keys) replaced by zeros."""
        shape = self.key_shapes[key]
        if key not in batch:
            return torch.zeros(batch_size * self.n_obs_steps, *shape, device=device)
        value = batch[key]
        if tuple(value.shape[2:]) != shape or value.shape[1] != self.n_obs_steps:
            raise ValueError(
                f"{key!r} must have shape (B, {self.n_obs_steps}, {', '.join(map(str, shape))}), "
                f"got {tuple(value.shape)}."
            )
        return torch.nan_to_num(value, nan=0.0, posinf=0.0, neginf=0.0).flatten(0, 1)

    def forward(self, batch: dict[str, Tensor]) -> Tensor:
        state = batch[OBS_STATE]
        batch_size, device = state.shape[0], state.device
        parts = [state.flatten(0, 1)]
        for group, keys in self.group_keys.items():
            encoder = self.encoders[group.replace(".", "_")]
            if ENCODERS[self.group_modality[group]].stacks_keys:
                images = torch.stack([self._input(batch, k, batch_size, device) for k in keys], dim=1)
                parts.append(encoder(images))
            else:
                parts.append(encoder(self._input(batch, keys[0], batch_size, device)))
        return torch.cat(parts, dim=-1).view(batch_size, -1)
