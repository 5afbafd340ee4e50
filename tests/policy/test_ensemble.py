"""The batched expert ensemble gives the experts' looped predictions, gradients and sampled actions."""

from __future__ import annotations

import copy

import pytest
import torch
from helpers import ACTION_DIM, random_batch, tiny_config
from tolerances import reordering_atol
from torch import nn

from lerobot_hemidiff.composition import compose_noise
from lerobot_hemidiff.configuration_hemidiff import ExpertSpec
from lerobot_hemidiff.ema import ema_update
from lerobot_hemidiff.experts import ModalityExpert
from lerobot_hemidiff.experts.ensemble import ExpertEnsemble
from lerobot_hemidiff.modeling_hemidiff import HemiDiffPolicy
from lerobot_hemidiff.sampling import make_noise_scheduler, reverse_diffusion


def unet_atol(policy, passes: int = 1, magnitude: float = 1.0) -> float:
    """Batched (bmm over experts) vs looped (a conv per expert) U-Net evaluations: the same sums in another order."""
    return reordering_atol(policy.model.experts[0].unet, passes=passes, magnitude=magnitude)


def mixed_config(**overrides):
    """rgb + pointcloud + tactile experts with different conditioning sizes."""
    experts = [
        ExpertSpec(name="rgb", modality="rgb", feature_dim=16),
        ExpertSpec(name="pointcloud", modality="pointcloud", feature_dim=24),
        ExpertSpec(name="tactile", modality="tactile", feature_dim=8),
    ]
    return tiny_config(experts=experts, **overrides)


def perturb(module: nn.Module, seed: int = 1) -> None:
    """Random non-trivial weights (lerobot's default init leaves some biases near zero)."""
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in module.parameters():
            p.add_(torch.randn(p.shape, generator=gen) * 0.05)


@pytest.fixture
def policy():
    torch.manual_seed(0)
    policy = HemiDiffPolicy(mixed_config())
    perturb(policy.model)
    return policy.eval()


def inputs(policy, batch_size=3, seed=0):
    gen = torch.Generator().manual_seed(seed)
    conds, _ = policy.model.encode(random_batch(policy.config, batch_size, seed=seed))
    noisy = torch.randn(batch_size, policy.config.horizon, ACTION_DIM, generator=gen)
    timesteps = torch.randint(0, policy.config.num_train_timesteps, (batch_size,), generator=gen)
    return noisy, timesteps, conds


def test_batched_noise_matches_loop_with_different_conditioning_sizes(policy):
    ensemble = ExpertEnsemble(policy.model.experts)
    noisy, timesteps, conds = inputs(policy)
    assert len({c.shape[-1] for c in conds}) == 3 and ensemble.batched
    with torch.no_grad():
        looped = policy.model.expert_noise(noisy, timesteps, conds)
        batched = ensemble.noise(noisy, timesteps, conds)
    assert batched.shape == (3, 3, policy.config.horizon, ACTION_DIM)
    torch.testing.assert_close(batched, looped, atol=unet_atol(policy), rtol=0)


def test_chunk_denoiser_matches_loop_at_every_scheduled_step(policy):
    ensemble = ExpertEnsemble(policy.model.experts)
    noisy, _, conds = inputs(policy)
    scheduler = make_noise_scheduler(policy.config)
    scheduler.set_timesteps(policy.config.num_train_timesteps)
    with torch.no_grad():
        denoiser = ensemble.prepare_chunk(conds, scheduler.timesteps)
        for i, t in enumerate(scheduler.timesteps):
            looped = policy.model.expert_noise(noisy, t.expand(3), conds)
            torch.testing.assert_close(denoiser(noisy, i), looped, atol=unet_atol(policy), rtol=0)
            torch.testing.assert_close(denoiser.at(noisy, t), looped, atol=unet_atol(policy), rtol=0)


@pytest.mark.parametrize("scheduler_type,steps", [("DDPM", None), ("DDIM", 4), ("DPMSolver", 5)])
def test_whole_reverse_loop_gives_the_same_actions(policy, scheduler_type, steps):
    config = policy.config
    config.noise_scheduler_type, config.num_inference_steps = scheduler_type, steps
    scheduler = make_noise_scheduler(config)
    ensemble = ExpertEnsemble(policy.model.experts)
    noisy, _, conds = inputs(policy)
    available = torch.ones(3, 3, dtype=torch.bool)
    with torch.no_grad():
        weights = policy.model.router(conds, available)
        scheduler.set_timesteps(steps or config.num_train_timesteps)
        denoiser = ensemble.prepare_chunk(conds, scheduler.timesteps)

        def looped(sample, t):
            return policy.model.composed_noise(sample, t.expand(3), conds, weights)

        def batched(sample, t):
            return compose_noise(denoiser.at(sample, t), *weights, policy.model.arm_masks)

        runs = []
        for fn in (looped, batched):
            scheduler.set_timesteps(steps or config.num_train_timesteps)  # resets a multistep solver's history
            runs.append(reverse_diffusion(scheduler, fn, noisy, generator=torch.Generator().manual_seed(7)))
    assert not torch.equal(runs[0], noisy)
    # one U-Net evaluation per reverse step; DPM-Solver++'s x0 estimate divides by sqrt(alphabar) (~0.02 at the first
    # step): it magnifies rounding ~50x
    atol = unet_atol(policy, passes=len(scheduler.timesteps)) * (50 if scheduler_type == "DPMSolver" else 1)
    torch.testing.assert_close(runs[1], runs[0], atol=atol, rtol=0)


def test_gradients_match_the_loop(policy):
    policy.train()
    noisy, timesteps, conds = inputs(policy)
    conds = [c.detach() for c in conds]
    target = torch.randn(3, 3, policy.config.horizon, ACTION_DIM)
    grads = []
    for fn in (policy.model.expert_noise, ExpertEnsemble(policy.model.experts).noise):
        policy.model.zero_grad()
        ((fn(noisy, timesteps, conds) - target) ** 2).sum().backward()
        grads.append({n: p.grad.clone() for n, p in policy.model.experts.named_parameters() if p.grad is not None})
    assert grads[0].keys() == grads[1].keys() and len(grads[0]) > 0
    unet_grads = [n for n in grads[0] if ".unet." in n]
    assert unet_grads and all(".unet." in n for n in grads[1])
    for name in grads[0]:  # the backward pass chains the layers a second time
        atol = unet_atol(policy, passes=2, magnitude=max(1.0, float(grads[0][name].abs().max())))
        torch.testing.assert_close(grads[1][name], grads[0][name], atol=atol, rtol=0, msg=name)


def test_cached_weights_follow_ema_optimizer_and_load_state_dict(policy):
    ensemble = ExpertEnsemble(policy.model.experts)
    noisy, timesteps, conds = inputs(policy)
    with torch.no_grad():
        before = ensemble.noise(noisy, timesteps, conds)
        assert ensemble.stacked() is ensemble.stacked()  # cached while weights are unchanged

        other = copy.deepcopy(policy.model)
        perturb(other, seed=5)
        ema_update(policy.model, other, decay=0.5)  # in-place, as HemiDiffPolicy.update()
        after_ema = ensemble.noise(noisy, timesteps, conds)
        assert not torch.allclose(after_ema, before)
        torch.testing.assert_close(
            after_ema,
            policy.model.expert_noise(noisy, timesteps, conds),
            atol=unet_atol(policy),
            rtol=0,
        )

    optimizer = torch.optim.SGD(policy.model.experts.parameters(), lr=0.1)
    ((policy.model.expert_noise(noisy, timesteps, [c.detach() for c in conds])) ** 2).mean().backward()
    optimizer.step()
    with torch.no_grad():
        torch.testing.assert_close(
            ensemble.noise(noisy, timesteps, conds),
            policy.model.expert_noise(noisy, timesteps, conds),
            atol=unet_atol(policy),
            rtol=0,
        )
        policy.model.load_state_dict(other.state_dict())
        torch.testing.assert_close(
            ensemble.noise(noisy, timesteps, conds),
            other.expert_noise(noisy, timesteps, conds),
            atol=unet_atol(policy),
            rtol=0,
        )


def test_loop_fallback_when_architectures_differ():
    torch.manual_seed(0)
    config = mixed_config()
    config.validate_features()
    small = copy.deepcopy(config)
    small.kernel_size = 3
    experts = nn.ModuleList(
        [
            ModalityExpert(config.experts[0], config),
            ModalityExpert(config.experts[1], small),
        ]
    )
    perturb(experts)
    ensemble = ExpertEnsemble(experts)
    assert not ensemble.batched
    noisy, timesteps, _ = inputs(HemiDiffPolicy(config))
    batch = random_batch(config, 3)
    with torch.no_grad():
        conds = [expert.encoder(batch) for expert in experts]
        expected = torch.stack([e(noisy, timesteps, c) for e, c in zip(experts, conds, strict=True)])
        torch.testing.assert_close(ensemble.noise(noisy, timesteps, conds), expected, atol=0, rtol=0)
        denoiser = ensemble.prepare_chunk(conds, torch.tensor([9, 4]))
        step = torch.stack([e(noisy, torch.full((3,), 4), c) for e, c in zip(experts, conds, strict=True)])
        torch.testing.assert_close(denoiser.at(noisy, 4), step, atol=0, rtol=0)


def test_gradient_checkpointing_in_training_uses_the_loop():
    policy = HemiDiffPolicy(mixed_config(gradient_checkpointing=True)).train()
    ensemble = ExpertEnsemble(policy.model.experts)
    noisy, timesteps, conds = inputs(policy)
    calls = []
    hook = policy.model.experts[0].unet.register_forward_hook(lambda *args: calls.append(1))
    ensemble.noise(noisy, timesteps, conds)
    hook.remove()
    assert calls == [1]
