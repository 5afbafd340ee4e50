"""Shape and dtype checks shared by the modality encoders."""

import torch
from torch import Tensor


def check_input(owner: str, what: str, x: Tensor, expected: tuple[int | str, ...]) -> None:
    """Raise unless `x` is a floating-point tensor whose shape matches `expected`.

    Args:
        owner: name of the encoder, used in the error message.
        what: what the tensor holds (e.g. "points"), used in the error message.
        x: the input tensor.
        expected: one entry per dimension; an int must match exactly, a str (e.g. "B") matches any size.
    """
    if not isinstance(x, Tensor):
        raise TypeError(f"{owner} expects a torch.Tensor of {what}, got {type(x).__name__}")
    pattern = f"({', '.join(map(str, expected))})"
    matches = x.ndim == len(expected) and all(
        isinstance(e, str) or e == s for e, s in zip(expected, x.shape, strict=True)
    )
    if not matches:
        raise ValueError(f"{owner} expects {pattern} {what}, got {tuple(x.shape)}")
    if not torch.is_floating_point(x):
        raise TypeError(f"{owner} expects floating-point {what}, got dtype {x.dtype}")
