"""Sampling with oracle experts: U-Nets that return the true clean chunk x0 (prediction_type=sample) or the true noise
of the current sample (epsilon) make `predict_action_chunk` return x0's executed slice, for every scheduler, step
count and router composition. The oracle's noise schedule is written out here, independently of diffusers."""

import math

import pytest
import torch
from helpers import imageless_config, random_batch
from lerobot.policies.diffusion.modeling_diffusion import DiffusionConditionalUnet1d

from lerobot_hemidiff.modeling_hemidiff import HemiDiffPolicy

TRAIN_STEPS = 20
SCHEDULES = [("DDIM", 1), ("DDIM", 3), ("DDIM", 10), ("DDPM", None), ("DDPM", 3), ("DPMSolver", 3)]
FIXED_LEFT, FIXED_RIGHT = [0.5, 0.25, 0.25], [0.2, 0.2, 0.6]
# Per-expert offsets (N, 2 arms) added to the oracle's prediction; each arm's fixed weights cancel its offsets.
OFFSETS = torch.tensor([[1.0, 1.0], [1.0, 2.0], [-3.0, -1.0]])


def squaredcos_alphas_cumprod(steps: int) -> torch.Tensor:
    """abar_t of the `squaredcos_cap_v2` schedule (Nichol & Dhariwal's cosine schedule, betas capped at 0.999)."""
    def alpha_bar(s):
        return math.cos((s + 0.008) / 1.008 * math.pi / 2) ** 2

    betas = torch.tensor([min(1 - alpha_bar((i + 1) / steps) / alpha_bar(i / steps), 0.999) for i in range(steps)],
                         dtype=torch.float64)
    return torch.cumprod(1 - betas, dim=0)


ALPHAS_CUMPROD = squaredcos_alphas_cumprod(TRAIN_STEPS)


def implied_noise(x: torch.Tensor, t: torch.Tensor, x0: torch.Tensor) -> torch.Tensor:
    """eps = (x_t - sqrt(abar_t) x0) / sqrt(1 - abar_t): the noise that puts x0 at x_t at timestep t (B,)."""
    abar = ALPHAS_CUMPROD[t].view(-1, 1, 1)
    return (x.double() - abar.sqrt() * x0.double()) / (1 - abar).sqrt()


def oracle_forward(x0: torch.Tensor, prediction_type: str, offset: torch.Tensor, calls: list):
    """A U-Net forward that predicts x0, or the implied noise of the sample x_t it is given at timestep t, plus
    `offset` (A,); it records (x_t, t) in `calls`."""
    def forward(x, timestep, global_cond=None):
        t = torch.as_tensor(timestep, device=x.device).long().expand(x.shape[0])
        calls.append((x.detach().clone(), t.clone()))
        prediction = x0 if prediction_type == "sample" else implied_noise(x, t, x0)
        return (prediction + offset).to(x.dtype)

    return forward


def install_oracles(policy, monkeypatch, x0, offsets=None):
    """Replace the forward of every expert's U-Net (raw and EMA) by an oracle and run the experts one after another
    (the ensemble's loop path: the batched path reads the U-Nets' weights, not their forward; test_ensemble.py checks
    that both agree). offsets: (N, A) per expert, default zero. Returns the list of the oracles' (x_t, t)."""
    calls = []
    for model in (policy.model, policy.ema_model):
        if model is None:
            continue
        monkeypatch.setattr(model.ensemble, "batched", False)
        unets = [m for m in model.modules() if isinstance(m, DiffusionConditionalUnet1d)]
        assert len(unets) == len(policy.expert_names)
        for i, unet in enumerate(unets):
            offset = torch.zeros(x0.shape[-1]) if offsets is None else offsets[i]
            monkeypatch.setattr(unet, "forward", oracle_forward(x0, policy.config.prediction_type, offset, calls))
    return calls


def oracle_policy(prediction_type, scheduler, steps, **overrides):
    torch.manual_seed(0)
    config = imageless_config(prediction_type=prediction_type, noise_scheduler_type=scheduler,
                              num_inference_steps=steps, num_train_timesteps=TRAIN_STEPS, coordination_lambda=0.0,
                              **overrides)
    return HemiDiffPolicy(config).eval()


def target_chunk(config, batch_size=3):
    """A clean chunk inside the clip range, every value different (so a wrong slice shows)."""
    gen = torch.Generator().manual_seed(1)
    return torch.rand(batch_size, config.horizon, config.action_dim, generator=gen) * 1.8 - 0.9


def executed(config, x0):
    start = config.n_obs_steps - 1
    return x0[:, start : start + config.n_action_steps]


@pytest.mark.parametrize("prediction_type", ["epsilon", "sample"])
@pytest.mark.parametrize(("scheduler", "steps"), SCHEDULES)
def test_oracle_experts_denoise_to_the_true_chunk(prediction_type, scheduler, steps, monkeypatch):
    policy = oracle_policy(prediction_type, scheduler, steps)
    x0 = target_chunk(policy.config)
    calls = install_oracles(policy, monkeypatch, x0)
    noise = torch.randn(x0.shape, generator=torch.Generator().manual_seed(2))
    actions = policy.predict_action_chunk(random_batch(policy.config, with_action=False), noise=noise)
    assert len(calls) == len(policy.expert_names) * (steps or TRAIN_STEPS)
    weights = policy.last_info["router_weights_left"]
    assert weights.min() > 0 and not torch.allclose(weights, torch.full_like(weights, 1 / 3))  # a real mixture
    torch.testing.assert_close(actions, executed(policy.config, x0), rtol=0, atol=1e-5)


@pytest.mark.parametrize("prediction_type", ["epsilon", "sample"])
@pytest.mark.parametrize("steps", [3, 10])
def test_ddim_steps_land_on_the_noise_level_of_the_next_timestep(prediction_type, steps, monkeypatch):
    """Deterministic DDIM with exact predictions walks x_t = sqrt(abar_t) x0 + sqrt(1 - abar_t) eps along the noise eps
    of its first step; the last step alone would hide a wrong timestep in the earlier ones."""
    policy = oracle_policy(prediction_type, "DDIM", steps)
    x0 = target_chunk(policy.config)
    calls = install_oracles(policy, monkeypatch, x0)
    noise = torch.randn(x0.shape, generator=torch.Generator().manual_seed(2))
    policy.predict_action_chunk(random_batch(policy.config, with_action=False), noise=noise)
    timesteps = [int(t[0]) for _, t in calls[:: len(policy.expert_names)]]
    assert len(timesteps) == steps and timesteps == sorted(set(timesteps), reverse=True)
    torch.testing.assert_close(calls[0][0], noise)
    first = implied_noise(*calls[0], x0)
    for x, t in calls[1:]:
        torch.testing.assert_close(implied_noise(x, t, x0), first, rtol=0, atol=1e-4, msg=f"timestep {int(t[0])}")


@pytest.mark.parametrize("prediction_type", ["epsilon", "sample"])
@pytest.mark.parametrize(("scheduler", "steps"), [("DDIM", 3), ("DDPM", None)])
def test_disagreeing_experts_compose_per_arm_to_the_true_chunk(prediction_type, scheduler, steps, monkeypatch):
    """Each expert is off by its own offset; only each arm's weights, applied to that arm's dimensions and summing to
    one, cancel the offsets."""
    policy = oracle_policy(prediction_type, scheduler, steps, router_mode="fixed",
                           router_fixed_weights=FIXED_LEFT + FIXED_RIGHT)
    config = policy.config
    assert (OFFSETS[:, 0] * torch.tensor(FIXED_LEFT)).sum() == 0 == (OFFSETS[:, 1] * torch.tensor(FIXED_RIGHT)).sum()
    offsets = torch.zeros(len(policy.expert_names), config.action_dim)
    offsets[:, config.left_arm_dims], offsets[:, config.right_arm_dims] = OFFSETS[:, :1], OFFSETS[:, 1:]
    x0 = target_chunk(config)
    install_oracles(policy, monkeypatch, x0, offsets)
    noise = torch.randn(x0.shape, generator=torch.Generator().manual_seed(2))
    actions = policy.predict_action_chunk(random_batch(config, with_action=False), noise=noise)
    torch.testing.assert_close(actions, executed(config, x0), rtol=0, atol=1e-5)
