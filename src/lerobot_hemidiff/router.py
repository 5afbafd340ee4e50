"""The perception router: per-arm weights over the experts from compressed features of all modalities (Eq. 6-7).

Modes: `asymmetric` (an MLP gives one softmax per arm, the paper), `global` (one softmax shared by both arms, Eq. 3),
`uniform` (equal fixed weights), `fixed` (user-given weights). Unavailable experts get weight 0 and the remaining
weights are renormalised per arm; for the softmax modes that is the same as masking their logits.

A router over a single expert, whatever its mode, has no parameters and draws no random numbers: both arms' weight
is exactly 1. (A softmax over one expert would be 1 with a gradient of exactly 0, and building its MLP would shift
every later random draw, so one RGB expert would no longer train and sample as LeRobot's DiffusionPolicy from the
same seed.)
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from .composition import check_some_expert, renormalize


class Router(nn.Module):
    """Maps the experts' (detached) conditioning features to per-arm weights (B, N) each (an MLP only for the softmax
    modes over two or more experts)."""

    def __init__(
        self,
        mode: str,
        feature_dims: list[int],
        hidden_dim: int = 128,
        fixed_weights: list[float] | None = None,
    ):
        super().__init__()
        self.mode = mode
        self.num_experts = n = len(feature_dims)
        if mode in ("asymmetric", "global") and n > 1:
            outputs = 2 * n if mode == "asymmetric" else n
            self.net = nn.Sequential(
                nn.Linear(sum(feature_dims) + n, hidden_dim),
                nn.Mish(),
                nn.Linear(hidden_dim, hidden_dim),
                nn.Mish(),
                nn.Linear(hidden_dim, outputs),
            )
        else:
            self.net = None
        base = torch.full((2, n), 1.0 / n)
        if mode == "fixed":
            values = torch.tensor(fixed_weights, dtype=torch.float32)
            if values.numel() == n:
                values = values.repeat(2)
            if values.numel() != 2 * n or bool((values < 0).any()):
                raise ValueError(f"`router_fixed_weights` must be {n} or {2 * n} non-negative values, got {fixed_weights}.")
            if n > 1:
                base = values.view(2, n)
        self.register_buffer("base_weights", base, persistent=False)

    def forward(
        self, features: list[Tensor], available: Tensor, enabled: Tensor | None = None
    ) -> tuple[Tensor, Tensor]:
        """Per-arm weights (w_left, w_right), each (B, N) with rows summing to 1.

        features: N tensors (B, D_i); available: (B, N) bool, the expert's modality is present (the features of
        unavailable experts are zeroed before they reach the MLP, which also sees these flags); enabled: (N,) or
        (B, N) bool, experts allowed to contribute (e.g. not in `disabled_modalities`). Experts that are unavailable
        or not enabled get weight 0 and the rest are renormalised: disabling an expert whose modality is present
        gives exactly the renormalised weights of the full router.
        """
        batch = available.shape[0]
        use = available if enabled is None else available & enabled
        if self.net is None:
            return (
                renormalize(self.base_weights[0].expand(batch, -1), use),
                renormalize(self.base_weights[1].expand(batch, -1), use),
            )
        check_some_expert(use)
        gated = [f * available[:, i, None] for i, f in enumerate(features)]
        logits = self.net(torch.cat([*gated, available.to(gated[0].dtype)], dim=-1))
        logits = logits.view(batch, -1, self.num_experts).masked_fill(~use[:, None, :], float("-inf"))
        weights = torch.softmax(logits, dim=-1)
        if self.mode == "global":
            return weights[:, 0], weights[:, 0]
        return weights[:, 0], weights[:, 1]
