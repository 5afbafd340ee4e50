"""A non-finite `observation.state` is refused at the `select_action` call that receives it, also mid-chunk (actions
still queued, nothing to denoise), and leaves the queues as they were: the next finite call returns the action that
would have come."""

import re

import pytest
import torch
from helpers import imageless_config, step_observation

from lerobot_hemidiff.modeling_hemidiff import HemiDiffPolicy

MESSAGE = re.escape("'observation.state' contains NaN or infinite values")


@pytest.fixture(scope="module")
def policy():
    torch.manual_seed(0)
    return HemiDiffPolicy(imageless_config(coordination_lambda=0.0)).eval()


CALLS_BEFORE = [0, 1, 3]
"""Finite calls before the bad one: 0 leaves the action queue empty (a chunk to denoise), 1 and 3 mid-chunk."""


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
@pytest.mark.parametrize("at", CALLS_BEFORE)
def test_a_non_finite_state_is_refused_and_the_queues_are_kept(policy, bad, at):
    n = policy.config.n_action_steps
    assert max(CALLS_BEFORE) < n
    obs = step_observation(policy.config)
    broken = {**obs, "observation.state": obs["observation.state"].clone()}
    broken["observation.state"][1, 2] = bad
    noise = torch.randn(3, policy.config.horizon, policy.config.action_dim, generator=torch.Generator().manual_seed(0))
    policy.reset()
    expected = [policy.select_action(obs, noise=noise) for _ in range(2 * n)]  # two chunks

    policy.reset()
    for _ in range(at):
        policy.select_action(obs, noise=noise)
    with pytest.raises(ValueError, match=MESSAGE):
        policy.select_action(broken, noise=noise)
    rest = [policy.select_action(obs, noise=noise) for _ in range(2 * n - at)]  # through the next chunk
    for step, (got, want) in enumerate(zip(rest, expected[at:], strict=True), start=at):
        assert torch.equal(got, want), f"action {step} after the refused call"
