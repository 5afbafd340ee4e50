"""Exponential moving average of the weights with Diffusion Policy's warm-up schedule."""

from __future__ import annotations

import torch
from torch import nn


def ema_decay(step: int, power: float, max_decay: float) -> float:
    """Decay after `step` previous updates: 1 - (1 + step) ** -power, clipped to [0, max_decay]."""
    return min(max(1.0 - (1.0 + step) ** -power, 0.0), max_decay)


@torch.no_grad()
def ema_update(average: nn.Module, model: nn.Module, decay: float) -> None:
    """average <- decay * average + (1 - decay) * model for parameters; buffers are copied."""
    avg_params = list(average.parameters())
    params = list(model.parameters())
    torch._foreach_lerp_(avg_params, [p.detach() for p in params], 1.0 - decay)
    for avg_buffer, buffer in zip(average.buffers(), model.buffers(), strict=True):
        avg_buffer.copy_(buffer)
