"""A DP3-style point-cloud expert in the policy: crop and FPS in the dataset's units from its statistics, trains and
predicts, and a checkpoint reproduces it with no dataset at hand."""

import re

import pytest
import torch
from helpers import ACTION_DIM, POINTS, STATE_DIM, input_features, random_batch, tiny_config

from lerobot_hemidiff.configuration_hemidiff import ExpertSpec
from lerobot_hemidiff.modeling_hemidiff import HemiDiffPolicy

KEY = "observation.pointcloud"
BOX = ((-0.3, -0.3, 0.0), (0.3, 0.3, 0.4))


def stats() -> dict:
    """Min-max statistics: the processor maps x, y in [-0.6, 0.6] m and z in [-0.2, 0.6] m to [-1, 1]."""
    return {
        KEY: {"min": torch.tensor([-0.6, -0.6, -0.2, 0.0, 0.0, 0.0]), "max": torch.tensor([0.6, 0.6, 0.6, 1, 1, 1])},
        "observation.state": {"min": -torch.ones(STATE_DIM), "max": torch.ones(STATE_DIM)},
        "action": {"min": -torch.ones(ACTION_DIM), "max": torch.ones(ACTION_DIM)},
    }


def dp3_config(**spec):
    expert = dict(name="dp3", modality="pointcloud", point_channels="xyz", workspace_box=BOX, num_points=8,
                  point_jitter_std=0.002, point_translation=0.01, point_dropout=0.1, feature_dim=16,
                  point_hidden_dims=(16, 32))
    expert.update(spec)
    return tiny_config(input_features=input_features(images=0, tactile=False), coordination_lambda=0.0,
                       experts=[ExpertSpec(**expert), ExpertSpec(name="state", modality="state")])


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    torch.manual_seed(0)
    policy = HemiDiffPolicy(dp3_config(), dataset_stats=stats()).train()
    optimiser = torch.optim.Adam(policy.get_optim_params(), lr=1e-3)
    loss, _ = policy.forward(random_batch(policy.config))
    loss.backward()
    optimiser.step()
    policy.update()
    path = tmp_path_factory.mktemp("dp3")
    policy.save_pretrained(path)
    return policy.eval(), path


def test_expert_with_crop_and_fps_trains_one_step_and_predicts(trained):
    policy, _ = trained
    encoder = policy.model.experts[0].encoder.encoders[KEY.replace(".", "_")]
    assert encoder.point_mlp[0].in_features == 3
    assert all(torch.isfinite(p).all() for p in policy.parameters())
    chunk = policy.predict_action_chunk(random_batch(policy.config, with_action=False))
    assert chunk.shape == (3, policy.config.n_action_steps, ACTION_DIM) and torch.isfinite(chunk).all()


def test_the_crop_is_in_metres_through_the_dataset_statistics(trained):
    policy, _ = trained
    sampler = policy.model.experts[0].encoder.point_samplers()[KEY]
    scale, offset = sampler.xyz_to_metres
    torch.testing.assert_close(scale, torch.tensor([[0.6, 0.6, 0.4]]).expand(POINTS[0], 3))
    torch.testing.assert_close(offset, torch.tensor([[0.0, 0.0, 0.2]]).expand(POINTS[0], 3))
    normalised = torch.zeros(1, POINTS[0], 6)
    normalised[0, :, 2] = -1.0  # z = -0.2 m, below the box
    assert sampler.has_points(normalised).tolist() == [False]
    normalised[0, 0, 2] = -0.5  # z = 0 m, on the box's floor
    assert sampler.has_points(normalised).tolist() == [True]


def test_checkpoint_reproduces_the_chunk_without_a_dataset(trained):
    policy, path = trained
    loaded = HemiDiffPolicy.from_pretrained(path)
    assert loaded.config.experts[0].workspace_box == BOX and loaded.config.experts[0].num_points == 8
    batch = random_batch(policy.config, with_action=False, seed=1)
    noise = torch.randn(3, policy.config.horizon, ACTION_DIM)
    assert torch.equal(policy.predict_action_chunk(batch, noise=noise), loaded.predict_action_chunk(batch, noise=noise))


def test_a_sample_without_a_point_in_the_box_masks_the_expert(trained):
    policy, _ = trained
    batch = random_batch(policy.config, with_action=False)
    batch[KEY][1, 0, :, 2] = -1.0  # sample 1's first observation step: every point below the box
    policy.predict_action_chunk(batch)
    weights = policy.last_info["router_weights_left"]
    assert weights[1, 0] == 0 and weights[0, 0] > 0 and weights[2, 0] > 0


def test_a_policy_without_statistics_or_checkpoint_names_the_key_and_the_fix():
    policy = HemiDiffPolicy(dp3_config()).eval()
    with pytest.raises(ValueError, match=re.escape(f"{KEY!r}: the expert crops, farthest-point samples or augments")):
        policy.predict_action_chunk(random_batch(policy.config, with_action=False))


def test_a_semantic_expert_keeps_its_feature_channels():
    # The other point-cloud fields' bad values are cases of tests/policy/test_config_rules.py.
    with pytest.raises(ValueError, match=re.escape("`point_channels` must be one of ('all', 'xyz') ('all' for a "
                                                   "semantic expert")):
        dp3_config(name="dp3", modality="semantic", point_channels="xyz")
