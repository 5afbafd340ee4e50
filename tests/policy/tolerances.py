"""Tolerances for two evaluations of one computation whose floating-point sums run in different orders (batched vs
looped experts, another CPU kernel or thread count), derived from the dtype and the computation's depth instead of
one machine's last digits.

A sum of n terms evaluated in another order differs by about sqrt(n) * eps of its magnitude (rounding errors add
like a random walk; Higham, Accuracy and Stability of Numerical Algorithms, 2002, section 2.8); a network adds that
once per weighted layer it chains, and a sampler once per reverse step. A real difference (another expert's output,
a wrong timestep or conditioning) moves the values by a fraction of their magnitude, far above this.
"""

import math

import torch
from torch import nn

WEIGHTED = (nn.Linear, nn.Conv1d, nn.Conv2d)


def reordering_atol(model: nn.Module, *, passes: int = 1, magnitude: float = 1.0,
                    dtype: torch.dtype = torch.float32) -> float:
    """Absolute tolerance for `passes` chained evaluations of `model` (values of about `magnitude`) summed in
    another order: passes * layers * sqrt(largest fan-in) * eps * magnitude."""
    layers = [m for m in model.modules() if isinstance(m, WEIGHTED)]
    fan_in = max(m.weight[0].numel() for m in layers)  # in_features, or in_channels x kernel
    return passes * len(layers) * math.sqrt(fan_in) * torch.finfo(dtype).eps * magnitude
