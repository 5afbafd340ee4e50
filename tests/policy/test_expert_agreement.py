"""`last_info["expert_cosine"]`: how much the experts' predictions agree along the sampling of each chunk."""

import torch
from helpers import random_batch, tiny_config

from lerobot_hemidiff.modeling_hemidiff import HemiDiffPolicy, expert_cosine


def test_expert_cosine_of_known_predictions():
    base = torch.randn(2, 8, 14)
    eps = torch.stack([base, 3.0 * base, -base])  # same direction, scaled, opposite
    cos = expert_cosine(eps)
    expected = torch.tensor([[1.0, 1.0, -1.0], [1.0, 1.0, -1.0], [-1.0, -1.0, 1.0]])
    assert torch.allclose(cos, expected, atol=1e-6)
    orthogonal = torch.zeros(2, 1, 1, 2)
    orthogonal[0, :, 0, 0], orthogonal[1, :, 0, 1] = 1.0, 1.0
    assert torch.allclose(expert_cosine(orthogonal), torch.eye(2))


def test_each_chunk_records_the_experts_mean_agreement_over_its_reverse_steps():
    torch.manual_seed(0)
    policy = HemiDiffPolicy(tiny_config()).eval()
    n = len(policy.expert_names)
    policy.predict_action_chunk(random_batch(policy.config, with_action=False), noise=torch.randn(3, 8, 14))
    cos = policy.last_info["expert_cosine"]
    assert cos.shape == (n, n) and n == 3
    assert torch.allclose(cos.diagonal(), torch.ones(n), atol=1e-5) and torch.allclose(cos, cos.T, atol=1e-6)
    assert bool((cos.abs() <= 1 + 1e-6).all()) and not torch.allclose(cos, torch.ones(n, n))
    seen = []
    original = policy.ema_model.ensemble.prepare_chunk

    def recording(*args):
        denoiser = original(*args)
        at = denoiser.at
        denoiser.at = lambda sample, t: seen.append(expert_cosine(out := at(sample, t))) or out
        return denoiser

    policy.ema_model.ensemble.prepare_chunk = recording
    policy.predict_action_chunk(random_batch(policy.config, with_action=False, seed=1), noise=torch.randn(3, 8, 14))
    assert len(seen) == policy.config.num_train_timesteps
    assert torch.allclose(policy.last_info["expert_cosine"], torch.stack(seen).mean(0))
