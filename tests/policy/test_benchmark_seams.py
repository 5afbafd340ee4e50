"""The public seams benchmarks use instead of patching the policy: `HemiDiffModel.batch_experts` (training through
the batched ensemble), `ExpertEnsemble.batched` (sampling with the experts looped), `last_info["chunk_seconds"]` (one
new `last_info` per denoised chunk), and benchmarks/latency.py timing the policy's own `predict_action_chunk` through
them."""

import sys
from pathlib import Path

import torch
from helpers import random_batch, tiny_config
from tolerances import reordering_atol

from lerobot_hemidiff.modeling_hemidiff import HemiDiffPolicy

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from benchmarks import latency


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
    deepest = max(policy.model.experts, key=lambda e: reordering_atol(e))  # batched vs looped: sums reordered
    assert torch.allclose(looped[0], batched[0], rtol=0, atol=reordering_atol(deepest, magnitude=float(looped[0])))
    assert len(looped[1]) == len(batched[1]) > 0
    for a, b in zip(looped[1], batched[1], strict=True):  # the backward pass chains the layers a second time
        atol = reordering_atol(deepest, passes=2, magnitude=max(1.0, float(a.abs().max())))
        assert torch.allclose(a, b, rtol=0, atol=atol)


def test_each_chunk_gets_a_new_last_info_with_its_wall_time():
    torch.manual_seed(0)
    policy = HemiDiffPolicy(tiny_config()).eval()
    batch = random_batch(policy.config, with_action=False)
    policy.predict_action_chunk(batch)
    first = policy.last_info
    policy.predict_action_chunk(batch)
    assert policy.last_info is not first
    assert 0 < first["chunk_seconds"] < 60 and 0 < policy.last_info["chunk_seconds"] < 60


def test_sampling_with_the_ensembles_batching_off_loops_the_experts_and_gives_the_same_chunk(monkeypatch):
    torch.manual_seed(0)
    policy = HemiDiffPolicy(tiny_config()).eval()
    batch = random_batch(policy.config, with_action=False)
    noise = torch.randn(3, policy.config.horizon, policy.config.action_dim)
    batched = policy.predict_action_chunk(batch, noise=noise)
    ensemble = policy.ema_model.ensemble  # what the policy samples with
    calls = []
    loop = ensemble.loop
    monkeypatch.setattr(ensemble, "loop", lambda *a: calls.append(1) or loop(*a))
    latency.set_batched(policy, False)
    looped = policy.predict_action_chunk(batch, noise=noise)
    assert len(calls) == policy.config.num_train_timesteps  # one looped evaluation per reverse step
    deepest = max(policy.model.experts, key=lambda e: reordering_atol(e))  # batched vs looped: sums reordered
    assert torch.allclose(batched, looped, rtol=0, atol=reordering_atol(deepest, passes=len(calls)))


def test_latency_times_the_policys_own_predict_action_chunk_at_the_variants_schedule(monkeypatch):
    torch.manual_seed(0)
    policy = HemiDiffPolicy(tiny_config(num_train_timesteps=100)).eval()
    batch = random_batch(policy.config, with_action=False)
    noise = torch.randn(3, policy.config.horizon, policy.config.action_dim)
    switches = latency.schedule_switches(policy, ["DDPM-100", "DDIM-10"])
    seen = []
    predict = policy.predict_action_chunk
    monkeypatch.setattr(policy, "predict_action_chunk",
                        lambda b, noise: seen.append(policy.noise_scheduler) or predict(b, noise=noise))
    chunk = latency.Chunk(policy, batch, noise, switches["DDIM-10"], batched=False)
    actions = chunk()
    assert seen and type(seen[0]).__name__ == "DDIMScheduler" and len(seen[0].timesteps) == 10
    assert (policy.config.noise_scheduler_type, policy.config.num_inference_steps) == ("DDIM", 10)
    assert not policy.ema_model.ensemble.batched
    assert chunk.own_seconds == [policy.last_info["chunk_seconds"]]
    assert actions.shape == (3, policy.config.n_action_steps, policy.config.action_dim)
    latency.Chunk(policy, batch, noise, switches["DDPM-100"])()
    assert type(seen[1]).__name__ == "DDPMScheduler" and len(seen[1].timesteps) == 100
    assert policy.ema_model.ensemble.batched
