"""Composition (Eq. 10-11) and routing: every router mode against a direct evaluation, masking, renormalisation."""

import pytest
import torch
from helpers import random_batch, tiny_config

from lerobot_hemidiff.composition import arm_masks, compose_noise, renormalize
from lerobot_hemidiff.modeling_hemidiff import HemiDiffPolicy
from lerobot_hemidiff.router import Router

MODES = {
    "asymmetric": {},
    "global": {},
    "uniform": {},
    "fixed": {"router_fixed_weights": [0.5, 0.3, 0.2, 0.1, 0.1, 0.8]},
}


def direct_composition(eps, w_left, w_right, left_dims, right_dims):
    """Eq. 10-11 written out element by element."""
    n, b, t, a = eps.shape
    out = torch.zeros(b, t, a)
    for batch in range(b):
        for dim in range(a):
            w = w_left if dim in left_dims else w_right
            assert (dim in left_dims) != (dim in right_dims)
            out[batch, :, dim] = sum(w[batch, i] * eps[i, batch, :, dim] for i in range(n))
    return out


@pytest.mark.parametrize("mode", list(MODES))
def test_composition_matches_equations_for_every_router_mode(mode):
    config = tiny_config(router_mode=mode, **MODES[mode])
    policy = HemiDiffPolicy(config)
    conds, available = policy.model.encode(random_batch(config, with_action=False))
    w_left, w_right = policy.model.router(conds, available)
    assert torch.allclose(w_left.sum(-1), torch.ones(3)) and torch.allclose(w_right.sum(-1), torch.ones(3))
    assert (w_left >= 0).all() and (w_right >= 0).all()
    if mode == "global" or mode == "uniform":
        assert torch.equal(w_left, w_right)
    if mode == "uniform":
        assert torch.allclose(w_left, torch.full_like(w_left, 1 / 3))
    if mode == "fixed":
        assert torch.allclose(w_left[0], torch.tensor([0.5, 0.3, 0.2]))
        assert torch.allclose(w_right[0], torch.tensor([0.1, 0.1, 0.8]))
    eps = torch.randn(3, 3, config.horizon, 14)
    composed = compose_noise(eps, w_left, w_right, policy.model.arm_masks)
    expected = direct_composition(eps, w_left, w_right, config.left_arm_dims, config.right_arm_dims)
    assert torch.allclose(composed, expected, atol=1e-6)


def test_asymmetric_router_gives_different_weights_per_arm():
    torch.manual_seed(0)
    router = Router("asymmetric", [5, 5])
    w_left, w_right = router([torch.randn(4, 5), torch.randn(4, 5)], torch.ones(4, 2, dtype=torch.bool))
    assert not torch.allclose(w_left, w_right)


def test_masks_follow_configured_layout_right_arm_first():
    masks = arm_masks(list(range(7, 14)), list(range(7)), 14)
    assert masks[0, 7:].eq(1).all() and masks[0, :7].eq(0).all()
    assert torch.equal(masks.sum(0), torch.ones(14))


@pytest.mark.parametrize("mode", list(MODES))
def test_disabled_expert_gets_zero_weight_and_others_renormalise(mode):
    config = tiny_config(router_mode=mode, **MODES[mode])
    policy = HemiDiffPolicy(config)
    conds, available = policy.model.encode(random_batch(config, with_action=False))
    full = policy.model.router(conds, available)
    enabled = torch.tensor([True, False, True])  # pointcloud disabled
    masked = policy.model.router(conds, available, enabled)
    for w_full, w_masked in zip(full, masked):
        assert torch.all(w_masked[:, 1] == 0)
        keep = w_full.clone()
        keep[:, 1] = 0
        assert torch.allclose(w_masked, keep / keep.sum(-1, keepdim=True), atol=1e-6)


def test_disabled_modalities_config_masks_expert_at_inference():
    config = tiny_config(disabled_modalities=["tactile"])
    policy = HemiDiffPolicy(config).eval()
    policy.predict_action_chunk(random_batch(config, with_action=False))
    assert torch.all(policy.last_info["router_weights_left"][:, 2] == 0)
    assert torch.all(policy.last_info["router_weights_right"][:, 2] == 0)
    assert torch.allclose(policy.last_info["router_weights_left"].sum(-1), torch.ones(3))


def test_all_masked_raises():
    with pytest.raises(ValueError, match="Every expert is masked"):
        renormalize(torch.ones(2, 3), torch.zeros(2, 3, dtype=torch.bool))
    config = tiny_config(disabled_modalities=["rgb", "pointcloud", "tactile"])
    policy = HemiDiffPolicy(config).eval()
    with pytest.raises(ValueError, match="Every expert is masked"):
        policy.predict_action_chunk(random_batch(config, with_action=False))


def test_missing_modality_is_masked_on_both_arms():
    config = tiny_config()
    policy = HemiDiffPolicy(config).eval()
    batch = random_batch(config, with_action=False)
    del batch["observation.pointcloud"]
    batch["observation.tactile"][1] = float("nan")
    policy.predict_action_chunk(batch)
    for arm in ("router_weights_left", "router_weights_right"):
        weights = policy.last_info[arm]
        assert torch.all(weights[:, 1] == 0)  # pointcloud missing for every sample
        assert weights[1, 2] == 0 and weights[0, 2] > 0  # tactile non-finite only for sample 1
        assert torch.allclose(weights.sum(-1), torch.ones(3))


@pytest.mark.parametrize("mode", ["asymmetric", "global"])
def test_features_of_an_unavailable_expert_do_not_change_the_other_weights(mode):
    torch.manual_seed(0)
    router = Router(mode, [5, 5, 5])
    features = [torch.randn(4, 5) for _ in range(3)]
    available = torch.tensor([[True, False, True]] * 4)
    weights = router(features, available)
    other = router([features[0], 100 * torch.randn(4, 5), features[2]], available)
    for w, w_other in zip(weights, other, strict=True):
        assert torch.equal(w, w_other)
        assert torch.all(w[:, 1] == 0)
    # Guard: the same change does move the weights while the expert is available.
    everything = torch.ones(4, 3, dtype=torch.bool)
    assert not torch.allclose(router(features, everything)[0],
                              router([features[0], 100 * torch.randn(4, 5), features[2]], everything)[0])
