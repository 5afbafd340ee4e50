"""The coordination energy inside the policy: reference from the training dataset, guidance, checkpoints."""

import numpy as np
import pytest
import torch
from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata
from lerobot.utils.feature_utils import dataset_to_policy_features
from tiny_dataset import write_tiny_dataset

from lerobot_hemidiff.configuration_hemidiff import HemiDiffConfig
from lerobot_hemidiff.coordination import (
    DEFAULT_ROBOT_DESCRIPTION,
    RobotDescriptionMismatchError,
)
from lerobot_hemidiff.modeling_hemidiff import HemiDiffPolicy

HOME = np.array([0.0, -0.96, 1.16, 0.0, 0.5, 0.0, 1.0] * 2, dtype=np.float32)


def config_for(meta, **overrides) -> HemiDiffConfig:
    features = dataset_to_policy_features(meta.features)
    defaults = dict(
        input_features={k: f for k, f in features.items() if k != "action"},
        output_features={"action": features["action"]},
        modalities=["tactile"], down_dims=(16, 32), diffusion_step_embed_dim=16, n_groups=4, horizon=8,
        n_action_steps=4, num_train_timesteps=10, device="cpu", push_to_hub=False,
    )
    defaults.update(overrides)
    return HemiDiffConfig(**defaults)


@pytest.fixture(scope="module")
def meta(tmp_path_factory):
    root = write_tiny_dataset(tmp_path_factory.mktemp("data") / "tiny", home=HOME)
    return LeRobotDatasetMetadata("local/tiny", root=root)


def observation(policy, meta):
    gen = torch.Generator().manual_seed(0)
    s = policy.config.n_obs_steps
    state = torch.as_tensor(HOME).expand(2, s, 14).clone()
    return {"observation.state": state, "observation.tactile": torch.rand(2, s, 16, 16, 4, generator=gen)}


def test_reference_comes_from_the_training_dataset(meta):
    policy = HemiDiffPolicy(config_for(meta), dataset_stats=meta.stats, dataset_meta=meta)
    assert len(policy.coordination.reference) == 20  # frames per episode
    rotation = policy.coordination.reference.rotation
    assert torch.allclose(rotation @ rotation.transpose(-1, -2), torch.eye(3).expand_as(rotation), atol=1e-5)


def test_guidance_lowers_energy_and_lambda_zero_is_unguided(meta):
    torch.manual_seed(0)
    guided = HemiDiffPolicy(config_for(meta, coordination_lambda=1.0, coordination_last_k_steps=None),  # every step
                            dataset_stats=meta.stats, dataset_meta=meta)
    unguided = HemiDiffPolicy(config_for(meta, coordination_lambda=0.0), dataset_stats=meta.stats, dataset_meta=meta)
    unguided.load_state_dict(guided.state_dict())
    guided.eval(), unguided.eval()
    batch, noise = observation(guided, meta), torch.randn(2, 8, 14)
    a_guided = guided.predict_action_chunk(batch, noise=noise)
    info = guided.last_info
    a_unguided = unguided.predict_action_chunk(batch, noise=noise)
    assert "coordination_energy_final" not in unguided.last_info
    assert (info["coordination_energy_final"] < info["coordination_energy_first_step"]).all()
    # Compare E over the executed window of both chunks against the same reference.
    guide = guided.guide_factory(guided, batch)
    start = guided.config.n_obs_steps - 1
    refs = guide.ref_translation[:, start:start + 4], guide.ref_rotation[:, start:start + 4]
    energy = guide.energy_fn
    assert energy(a_guided, *refs).sum() < energy(a_unguided, *refs).sum()


def test_default_guides_the_last_10_of_ddpm_100_steps(meta):
    policy = HemiDiffPolicy(config_for(meta, num_train_timesteps=100), dataset_stats=meta.stats, dataset_meta=meta)
    assert policy.config.coordination_lambda == 1.0 and policy.config.coordination_last_k_steps == 10
    calls = []
    factory = policy.guide_factory

    def recording_factory(p, batch):
        guide = factory(p, batch)
        calls.append(guide)
        return guide

    policy.guide_factory = recording_factory
    policy.eval().predict_action_chunk(observation(policy, meta), noise=torch.randn(2, 8, 14))
    assert [record.timestep for record in calls[0].history] == list(range(9, -1, -1))


def test_checkpoint_keeps_reference_and_kinematics(meta, tmp_path):
    policy = HemiDiffPolicy(config_for(meta), dataset_stats=meta.stats, dataset_meta=meta).eval()
    policy.save_pretrained(tmp_path)
    loaded = HemiDiffPolicy.from_pretrained(tmp_path)  # no dataset: the checkpoint fills reference and ranges
    for name in ("translation", "rotation", "proprio"):
        assert torch.equal(getattr(loaded.coordination.reference, name), getattr(policy.coordination.reference, name))
    assert torch.equal(loaded.coordination.energy.action_min, policy.coordination.energy.action_min)
    batch, noise = observation(policy, meta), torch.randn(2, 8, 14)
    assert torch.equal(loaded.predict_action_chunk(batch, noise=noise), policy.predict_action_chunk(batch, noise=noise))


def test_loading_on_another_robot_description_raises(meta, tmp_path):
    policy = HemiDiffPolicy(config_for(meta), dataset_stats=meta.stats, dataset_meta=meta)
    policy.save_pretrained(tmp_path / "ckpt")
    other = tmp_path / "other_robot.xml"
    text = DEFAULT_ROBOT_DESCRIPTION.read_text()
    mount = '<body name="left/arm_mount" pos="-0.469 0 0'
    other.write_text(text.replace(f'{mount}">', f'{mount}.01">', 1))
    assert other.read_text() != text
    config = HemiDiffConfig.from_pretrained(tmp_path / "ckpt")
    config.robot_description = str(other)
    with pytest.raises(RobotDescriptionMismatchError, match="robot description"):
        HemiDiffPolicy.from_pretrained(tmp_path / "ckpt", config=config)


def test_checkpoint_reference_wins_over_a_new_training_dataset(meta, tmp_path):
    """Fine-tuning (lerobot-train --policy.path) passes another dataset: the checkpoint's reference is kept."""
    policy = HemiDiffPolicy(config_for(meta), dataset_stats=meta.stats, dataset_meta=meta)
    policy.save_pretrained(tmp_path / "ckpt")
    other = LeRobotDatasetMetadata(
        "local/other", root=write_tiny_dataset(tmp_path / "other", frames=30, seed=3, home=HOME)
    )
    loaded = HemiDiffPolicy.from_pretrained(tmp_path / "ckpt", dataset_stats=other.stats, dataset_meta=other)
    assert len(loaded.coordination.reference) == 20
    assert torch.equal(loaded.coordination.reference.translation, policy.coordination.reference.translation)
