"""Small HemiDiff configs and batches for policy tests (tiny networks, CPU-fast)."""

from __future__ import annotations

import torch
from lerobot.configs.types import FeatureType, PolicyFeature

from lerobot_hemidiff.configuration_hemidiff import HemiDiffConfig

ACTION_DIM = 14
STATE_DIM = 14
IMAGE_SHAPE = (3, 64, 64)
POINTS = (32, 6)
TACTILE = (16, 16, 4)


def input_features(images: int = 1, pointcloud: bool = True, tactile: bool = True) -> dict[str, PolicyFeature]:
    features = {"observation.state": PolicyFeature(type=FeatureType.STATE, shape=(STATE_DIM,))}
    for i in range(images):
        features[f"observation.images.cam{i}"] = PolicyFeature(type=FeatureType.VISUAL, shape=IMAGE_SHAPE)
    if pointcloud:
        features["observation.pointcloud"] = PolicyFeature(type=FeatureType.STATE, shape=POINTS)
    if tactile:
        features["observation.tactile"] = PolicyFeature(type=FeatureType.STATE, shape=TACTILE)
    return features


def tiny_config(**overrides) -> HemiDiffConfig:
    features = overrides.pop("input_features", None) or input_features()
    defaults = dict(
        input_features=features,
        output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(ACTION_DIM,))},
        down_dims=(16, 32),
        diffusion_step_embed_dim=16,
        n_groups=4,
        horizon=8,
        n_action_steps=4,
        num_train_timesteps=10,
        router_hidden_dim=16,
        device="cpu",
        push_to_hub=False,
    )
    defaults.update(overrides)
    return HemiDiffConfig(**defaults)


IMAGELESS_EXPERTS = ["pointcloud", "tactile", "state"]
"""The experts of `imageless_config`, in order."""


def imageless_config(**overrides) -> HemiDiffConfig:
    """`tiny_config` without a camera: a point-cloud, a tactile and a state expert (no ResNet: the fastest to build
    and run with three experts)."""
    return tiny_config(input_features=input_features(images=0), modalities=list(IMAGELESS_EXPERTS), **overrides)


def random_batch(config: HemiDiffConfig, batch_size: int = 3, with_action: bool = True, seed: int = 0) -> dict:
    gen = torch.Generator().manual_seed(seed)
    s = config.n_obs_steps
    batch = {
        key: torch.rand(batch_size, s, *ft.shape, generator=gen) * 2 - 1
        for key, ft in config.input_features.items()
    }
    if with_action:
        batch["action"] = torch.rand(batch_size, config.horizon, ACTION_DIM, generator=gen) * 2 - 1
        batch["action_is_pad"] = torch.zeros(batch_size, config.horizon, dtype=torch.bool)
    return batch


def step_observation(config: HemiDiffConfig, batch_size: int = 3, seed: int = 0) -> dict:
    """One env step's observation (B, *shape), as `select_action` receives it from lerobot-eval."""
    return {k: v[:, -1] for k, v in random_batch(config, batch_size, with_action=False, seed=seed).items()}
