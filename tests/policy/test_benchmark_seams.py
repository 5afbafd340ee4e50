"""The public seams benchmarks use instead of patching the policy: `HemiDiffModel.batch_experts` (training through
the batched ensemble) and `last_info["chunk_seconds"]` (one new `last_info` per denoised chunk)."""

import torch
from helpers import random_batch, tiny_config

from lerobot_hemidiff.modeling_hemidiff import HemiDiffPolicy


def _loss_and_grads(policy, batch):
    policy.zero_grad()
    torch.manual_seed(1)  # the same noise and timesteps in both runs
    loss, _ = policy.forward(batch)
    loss.backward()
    return loss.detach(), [p.grad.clone() for p in policy.get_optim_params() if p.grad is not None]


def test_batch_experts_trains_through_the_ensemble_with_the_loops_loss_and_gradients(monkeypatch):
    torch.manual_seed(0)
    policy = HemiDiffPolicy(tiny_config()).train()
    batch = random_batch(policy.config)
    assert policy.model.batch_experts is False  # training keeps the loop by default
    looped = _loss_and_grads(policy, batch)
    calls = []
    noise = policy.model.ensemble.noise
    monkeypatch.setattr(policy.model.ensemble, "noise", lambda *a: calls.append(1) or noise(*a))
    policy.model.batch_experts = True
    batched = _loss_and_grads(policy, batch)
    assert calls, "batch_experts did not route expert_noise through ExpertEnsemble.noise"
    assert torch.allclose(looped[0], batched[0], atol=1e-5)
    assert len(looped[1]) == len(batched[1]) > 0
    for a, b in zip(looped[1], batched[1], strict=True):
        assert torch.allclose(a, b, atol=1e-4)


def test_each_chunk_gets_a_new_last_info_with_its_wall_time():
    torch.manual_seed(0)
    policy = HemiDiffPolicy(tiny_config()).eval()
    batch = random_batch(policy.config, with_action=False)
    policy.predict_action_chunk(batch)
    first = policy.last_info
    policy.predict_action_chunk(batch)
    assert policy.last_info is not first
    assert 0 < first["chunk_seconds"] < 60 and 0 < policy.last_info["chunk_seconds"] < 60
