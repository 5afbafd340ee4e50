"""Per-expert observation conditioning: modality encoders + proprioception over the observation window.

An expert reads its observation keys and `observation.state` for `n_obs_steps` steps and produces one global
conditioning vector (B, output_dim) for its U-Net (FiLM), as in Diffusion Policy. It also says, per sample, whether its
modality is available: a key missing from the batch or holding non-finite values makes the expert unavailable (the
router then gives it weight 0). A Feature Concat expert (modality `concat`) instead zero-fills a missing or non-finite
sub-modality, since it has no other expert to fall back on. A point-cloud expert with a workspace crop is also
unavailable for a sample whose cloud has no point in the box (at any observation step).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from lerobot.utils.constants import OBS_STATE
from torch import Tensor, nn

from ..configuration_hemidiff import ExpertSpec, HemiDiffConfig
from ..encoders import PointCloudEncoder, PointSampler, RgbEncoder, TactileEncoder
from ..modalities import SENSOR_MODALITIES, key_modality, table_row
from ..normalization import RawUnits, guard_stats


Builder = Callable[[list[str], tuple[int, ...], ExpertSpec, HemiDiffConfig], nn.Module]
"""Makes an encoder from the keys it reads, the shape of one key, the expert's spec and the policy's config."""


@dataclass(frozen=True)
class EncoderKind:
    """How a sensor modality is encoded: `build` makes the encoder."""

    build: Builder
    stacks_keys: bool = False
    """One encoder reads all the expert's keys of the modality, stacked in dim 1 (cameras); else one per key."""


def _rgb_encoder(keys: list[str], shape: tuple[int, ...], spec: ExpertSpec, config: HemiDiffConfig) -> nn.Module:
    return RgbEncoder(
        image_shape=shape,
        num_cameras=len(keys),
        feature_dim=spec.feature_dim,
        resize_shape=tuple(spec.resize_shape) if spec.resize_shape else None,
        crop_shape=tuple(spec.crop_shape) if spec.crop_shape else None,
        crop_is_random=spec.crop_is_random,
        backbone=spec.vision_backbone,
        pretrained_weights=spec.pretrained_backbone_weights,
        use_group_norm=spec.use_group_norm,
        spatial_softmax_num_keypoints=spec.spatial_softmax_num_keypoints,
        share_camera_encoder=spec.share_camera_encoder,
    )


def _point_encoder(modality: str) -> Builder:
    """The builder of the DP3 encoder of a point-set key of `modality`, its sampler set from the spec: the spec's
    `point_channels` applies unless the modality keeps all its channels (semantic features)."""
    chooses_channels = not table_row(modality).keeps_all_channels

    def build(keys: list[str], shape: tuple[int, ...], spec: ExpertSpec, config: HemiDiffConfig) -> nn.Module:
        sampler = PointSampler(
            in_channels=shape[1],
            xyz_only=chooses_channels and spec.point_channels == "xyz",
            num_points=spec.num_points,
            workspace_box=spec.workspace_box,
            jitter_std=spec.point_jitter_std,
            translation=spec.point_translation,
            dropout=spec.point_dropout,
            window=config.n_obs_steps,
            name=keys[0],
            points=shape[0],
        )
        return PointCloudEncoder(shape[1], spec.feature_dim, tuple(spec.point_hidden_dims), sampler)

    return build


def _tactile_encoder(keys: list[str], shape: tuple[int, ...], spec: ExpertSpec, config: HemiDiffConfig) -> nn.Module:
    return TactileEncoder(pad_shape=shape, feature_dim=spec.feature_dim, channels=tuple(spec.tactile_channels))


ENCODERS = {
    "rgb": EncoderKind(_rgb_encoder, stacks_keys=True),
    "pointcloud": EncoderKind(_point_encoder("pointcloud")),
    "semantic": EncoderKind(_point_encoder("semantic")),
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
        self.zero_fill = table_row(spec.modality).combines_sensors
        self.n_obs_steps = config.n_obs_steps
        groups: dict[str, list[str]] = {}
        self.group_modality: dict[str, str] = {}
        for key in spec.input_keys:
            modality = key_modality(spec.modality, key, features)
            group = modality if ENCODERS[modality].stacks_keys else key
            groups.setdefault(group, []).append(key)
            self.group_modality[group] = modality
        self.group_keys = groups
        self.key_shapes = {k: tuple(features[k].shape) for k in spec.input_keys}
        self.key_features = {k: features[k] for k in spec.input_keys}
        self.encoders = nn.ModuleDict({
            g.replace(".", "_"): ENCODERS[self.group_modality[g]].build(keys, self.key_shapes[keys[0]], spec, config)
            for g, keys in groups.items()
        })
        state_dim = config.robot_state_feature.shape[0]
        step_dim = state_dim + sum(enc.output_dim for enc in self.encoders.values())
        self.output_dim = step_dim * self.n_obs_steps
        self.input_keys = list(spec.input_keys)

    def point_samplers(self) -> dict[str, PointSampler]:
        """The point sampler of each point-cloud key."""
        return {
            keys[0]: encoder.sampler
            for keys, encoder in zip(self.group_keys.values(), self.encoders.values(), strict=True)
            if isinstance(encoder, PointCloudEncoder)
        }

    def use_dataset_stats(self, stats: dict[str, dict], norm_map: dict) -> None:
        """Give each point sampler that works in metres the processor's map from normalised xyz back to the
        dataset's units, read off LeRobot's unnormaliser with `stats` (the processor's statistics, guarded)."""
        for key, sampler in self.point_samplers().items():
            if sampler.metric:
                feature = self.key_features[key]
                units = RawUnits({key: feature}, norm_map, {key: stats[key]} if key in stats else {})
                offset = units.raw(key, torch.zeros(feature.shape))[..., :3]
                sampler.set_xyz_to_metres(units.raw(key, torch.ones(feature.shape))[..., :3] - offset, offset)

    def availability(self, batch: dict[str, Tensor], batch_size: int, device: torch.device) -> Tensor:
        """(B,) bool: the expert's modality is present and finite for that sample, and each cropped point cloud keeps
        a point at every observation step (always True for concat)."""
        available = torch.ones(batch_size, dtype=torch.bool, device=device)
        if self.zero_fill:
            return available
        samplers = self.point_samplers()
        for key in self.input_keys:
            if key not in batch:
                return torch.zeros_like(available)
            available &= torch.isfinite(batch[key]).flatten(1).all(dim=1)
            if key in samplers:
                available &= samplers[key].has_points(batch[key]).all(dim=1)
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


def use_dataset_stats(model: nn.Module, dataset_stats: dict | None, config: HemiDiffConfig) -> None:
    """Give the point samplers of every expert in `model` the normalisation the processor applies (the dataset's
    statistics, guarded as `make_hemidiff_pre_post_processors` guards them), so that their crop, sampling and
    augmentation work in the dataset's units. Without statistics (a policy about to load a checkpoint) the samplers
    keep their maps, which the checkpoint then fills."""
    if dataset_stats is None:
        return
    stats = guard_stats(dataset_stats, config.normalization_min_range, config.normalization_min_std)
    for module in model.modules():
        if isinstance(module, ConditionEncoder):
            module.use_dataset_stats(stats, config.normalization_mapping)
