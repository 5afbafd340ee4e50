"""Noise-level composition of the experts with per-arm weights and binary arm masks (Eq. 10-11).

`eps = sum_i (w_L[i] * M_L + w_R[i] * M_R) * eps_i`: each expert's prediction is computed once and shared by both
arms; the masks partition the action dimensions (grippers included), so each dimension gets exactly one arm's
convex combination of the experts.
"""

from __future__ import annotations

import torch
from torch import Tensor


def arm_masks(left_dims: list[int], right_dims: list[int], action_dim: int) -> Tensor:
    """Binary masks (2, action_dim): row 0 is M_L, row 1 is M_R."""
    masks = torch.zeros(2, action_dim)
    masks[0, list(left_dims)] = 1.0
    masks[1, list(right_dims)] = 1.0
    return masks


def check_some_expert(available: Tensor, detail: str = ": nothing to compose") -> None:
    """Raise a ValueError when a row of `available` (B, N) bool holds no expert; `detail` ends the message."""
    if not bool(available.any(dim=-1).all()):
        raise ValueError(f"Every expert is masked (missing, non-finite or disabled modality){detail}.")


def renormalize(weights: Tensor, available: Tensor) -> Tensor:
    """Zero the weights of unavailable experts and renormalise each row to sum to 1.

    weights: (B, N) non-negative; available: (B, N) bool. Raises if a row has no available expert.
    """
    check_some_expert(available)
    kept = weights * available
    return kept / kept.sum(dim=-1, keepdim=True).clamp_min(torch.finfo(weights.dtype).tiny)


def compose_noise(expert_eps: Tensor, weights_left: Tensor, weights_right: Tensor, masks: Tensor) -> Tensor:
    """Composed noise (B, T, A) from expert predictions (N, B, T, A) and per-arm weights (B, N).

    masks: (2, A) from `arm_masks`.
    """
    per_dim = weights_left[:, :, None] * masks[0] + weights_right[:, :, None] * masks[1]  # (B, N, A)
    return torch.einsum("nbta,bna->bta", expert_eps, per_dim)
