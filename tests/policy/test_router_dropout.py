"""Router modality dropout (`router_modality_dropout`): while training, the router's loss sees experts masked at
random, never every available expert of a sample; evaluation drops nothing; the experts' own losses never see it."""

import pytest
import torch
from helpers import IMAGELESS_EXPERTS, imageless_config, random_batch

from lerobot_hemidiff.modeling_hemidiff import HemiDiffPolicy

BATCH = 256


def availability_batch(config):
    """A batch whose availability pattern is known: tactile non-finite on every 2nd sample, the point cloud on every
    3rd; the state expert is always available. Returns the batch and its (B, N) availability."""
    batch = random_batch(config, batch_size=BATCH)
    no_tactile, no_points = torch.arange(BATCH) % 2 == 0, torch.arange(BATCH) % 3 == 0
    batch["observation.tactile"][no_tactile] = float("nan")
    batch["observation.pointcloud"][no_points] = float("inf")
    available = torch.stack([~no_points, ~no_tactile, torch.ones(BATCH, dtype=torch.bool)], dim=1)
    return batch, available


def router_mask(weights):
    """The experts the router composed for each sample: a masked expert gets weight exactly 0 on both arms."""
    left, right = weights
    assert torch.equal(left > 0, right > 0)
    return left > 0


@pytest.fixture(scope="module")
def policies():
    """The same weights with dropout 0 and 0.9."""
    torch.manual_seed(0)
    plain = HemiDiffPolicy(imageless_config(router_modality_dropout=0.0))
    dropping = HemiDiffPolicy(imageless_config(router_modality_dropout=0.9))
    dropping.load_state_dict(plain.state_dict())
    assert plain.expert_names == dropping.expert_names == IMAGELESS_EXPERTS
    return plain, dropping


def seeded_losses(policy, batch, seed=0):
    """compute_losses with the same noise and timesteps on every call."""
    torch.manual_seed(seed)
    return policy.compute_losses(batch)


def test_training_dropout_drops_some_available_experts_but_never_all_of_a_sample(policies):
    _, dropping = policies
    batch, available = availability_batch(dropping.config)
    dropping.train()
    masks = torch.stack([router_mask(seeded_losses(dropping, batch, seed)[1]) for seed in range(4)])
    assert not (masks & ~available).any(), "an unavailable expert was given weight"
    assert masks.any(dim=-1).all(), "every available expert of a sample was dropped"
    single = available.sum(-1) == 1  # nothing to drop where only one expert is available
    assert torch.equal(masks[:, single], available[single].expand(len(masks), -1, -1))
    dropped = available & ~masks
    assert dropped.any(), "dropout 0.9 dropped no expert"
    for i, name in enumerate(IMAGELESS_EXPERTS):
        assert dropped[..., i].any(), f"expert {name!r} was never dropped"


@pytest.mark.parametrize("dropout", [0.0, 0.9])
def test_evaluation_mode_and_zero_dropout_drop_nothing(policies, dropout):
    policy = policies[dropout > 0]
    batch, available = availability_batch(policy.config)
    policy.eval()
    assert torch.equal(router_mask(seeded_losses(policy, batch)[1]), available)
    obs = {k: v for k, v in batch.items() if not k.startswith("action")}
    policy.predict_action_chunk({k: v[:8] for k, v in obs.items()})
    assert torch.equal(policy.last_info["router_weights_left"] > 0, available[:8])
    if dropout == 0:
        policy.train()
        assert torch.equal(router_mask(seeded_losses(policy, batch)[1]), available)


def test_the_experts_losses_do_not_see_the_dropout(policies):
    plain, dropping = policies
    batch, _ = availability_batch(plain.config)
    plain.train(), dropping.train()
    without, _ = seeded_losses(plain, batch)
    with_dropout, _ = seeded_losses(dropping, batch)
    assert without.keys() == with_dropout.keys() == {*IMAGELESS_EXPERTS, "router"}
    for name in IMAGELESS_EXPERTS:
        assert torch.equal(without[name], with_dropout[name]), name
    assert not torch.equal(without["router"], with_dropout["router"])  # guard: the dropout did act
