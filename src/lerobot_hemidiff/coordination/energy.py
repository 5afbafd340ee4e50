"""The coordination energy (Eq. 8): how far the arms' relative TCP pose is from the demonstrations' reference.

For one action ``a`` with relative pose ``T_rel = T_L(a)^-1 T_R(a)`` and reference ``Delta_ref = (R_ref, t_ref)``:

    e(a) = w_t * ||t_rel - t_ref||^2  +  w_r * theta(R_ref^T R_rel)^2

(translation in squared metres, ``theta`` the geodesic angle in radians, i.e. the norm of the log map of
``Delta_ref^-1 T_rel``'s rotation). The energy of a chunk is the sum of ``e`` over its actions, so each
action's gradient does not depend on the horizon. Forward kinematics is applied to UNnormalised joint
actions: the model works on actions min-max normalised to [-1, 1] and the energy differentiates through
``a = (x + 1) / 2 * (max - min) + min`` (LeRobot's MIN_MAX inverse).
"""

from __future__ import annotations

import torch
from torch import nn

from .kinematics import BimanualKinematics

_MIN_SIN_SQUARED = 1e-12
"""Floor on sin(theta)^2 inside the square root, keeping the angle's gradient finite at zero error."""


def _min_max_span(low: torch.Tensor, high: torch.Tensor) -> torch.Tensor:
    span = high - low
    return torch.where(span == 0, torch.full_like(span, 1e-8), span)


def min_max_normalize(values: torch.Tensor, low: torch.Tensor, high: torch.Tensor) -> torch.Tensor:
    """LeRobot's MIN_MAX normalisation to [-1, 1] (a constant dimension maps to -1)."""
    return 2.0 * (values - low) / _min_max_span(low, high) - 1.0


def min_max_unnormalize(values: torch.Tensor, low: torch.Tensor, high: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`min_max_normalize`: ``(x + 1) / 2 * (high - low) + low``."""
    return (values + 1.0) / 2.0 * _min_max_span(low, high) + low


def rotation_angle(rotation: torch.Tensor) -> torch.Tensor:
    """Geodesic angle (radians, in [0, pi]) of rotation matrices ``(..., 3, 3)``.

    Computed as ``atan2(sin, cos)`` from the skew and trace parts (accurate at small angles, unlike
    ``acos``); the floor on ``sin^2`` keeps the gradient finite, including at the identity.
    """
    cos = ((rotation.diagonal(dim1=-2, dim2=-1).sum(-1) - 1.0) / 2.0).clamp(-1.0, 1.0)
    skew = torch.stack(
        [
            rotation[..., 2, 1] - rotation[..., 1, 2],
            rotation[..., 0, 2] - rotation[..., 2, 0],
            rotation[..., 1, 0] - rotation[..., 0, 1],
        ],
        dim=-1,
    )
    sin_squared = (skew.square().sum(-1) / 4.0).clamp_min(_MIN_SIN_SQUARED)
    return torch.atan2(sin_squared.sqrt(), cos)


def relative_pose_errors(
    relative: torch.Tensor, ref_translation: torch.Tensor, ref_rotation: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Translation error (m) and rotation error (rad) of relative poses ``(..., 4, 4)`` against references
    ``(..., 3)`` and ``(..., 3, 3)``."""
    translation_error = (relative[..., :3, 3] - ref_translation).norm(dim=-1)
    rotation_error = rotation_angle(ref_rotation.transpose(-1, -2) @ relative[..., :3, :3])
    return translation_error, rotation_error


class CoordinationEnergy(nn.Module):
    """Coordination energy of normalised action chunks against per-action references.

    Args:
        kinematics: the arms' forward kinematics.
        action_min, action_max: ``(D,)`` dataset min/max of the actions (LeRobot MIN_MAX stats); ``None``
            leaves them unset until a checkpoint is loaded (using the energy before that raises).
        translation_weight: ``w_t``, per squared metre of relative-translation error.
        rotation_weight: ``w_r``, per squared radian of relative-rotation error.

    The default weights read E as a Gaussian negative log-likelihood ``x^2 / (2 sigma^2)`` with
    ``sigma`` ~2.2 cm and ~0.1 rad, so that ``lambda = 1`` is plain posterior (classifier-style) guidance
    at a tolerance typical of a coordinated carry or handover.
    """

    def __init__(
        self,
        kinematics: BimanualKinematics,
        action_min: torch.Tensor | None,
        action_max: torch.Tensor | None,
        translation_weight: float = 1000.0,
        rotation_weight: float = 50.0,
    ):
        super().__init__()
        if translation_weight < 0 or rotation_weight < 0:
            raise ValueError(f"coordination weights must be >= 0, got ({translation_weight}, {rotation_weight})")
        if (action_min is None) != (action_max is None):
            raise ValueError("give both action_min and action_max, or neither")
        self.kinematics = kinematics
        self.translation_weight, self.rotation_weight = float(translation_weight), float(rotation_weight)
        if action_min is None:
            action_min = action_max = torch.zeros(0)
        action_min = torch.as_tensor(action_min, dtype=torch.float32).flatten()
        action_max = torch.as_tensor(action_max, dtype=torch.float32).flatten()
        if action_min.numel() and (action_min.shape != action_max.shape or action_min.numel() < kinematics.action_dim_min):
            raise ValueError(
                f"action_min {tuple(action_min.shape)} and action_max {tuple(action_max.shape)} must be equal-length "
                f"vectors of at least {kinematics.action_dim_min} dims"
            )
        self.register_buffer("action_min", action_min)
        self.register_buffer("action_max", action_max)

    def unnormalize(self, actions: torch.Tensor) -> torch.Tensor:
        """Joint actions from min-max normalised ones in [-1, 1] (LeRobot's MIN_MAX inverse)."""
        if self.action_min.numel() == 0:
            raise RuntimeError(
                "the coordination energy has no action range: build it with action_min/action_max "
                "(dataset stats) or load a checkpoint that holds them"
            )
        return min_max_unnormalize(actions, self.action_min, self.action_max)

    def per_action(
        self, actions: torch.Tensor, ref_translation: torch.Tensor, ref_rotation: torch.Tensor
    ) -> dict[str, torch.Tensor]:
        """Per-action ``energy`` (weighted), ``translation_error`` (m) and ``rotation_error`` (rad), each
        ``(...,)``, for normalised actions ``(..., D)`` and references ``(..., 3)``, ``(..., 3, 3)``."""
        if self.action_min.numel() and actions.shape[-1] != self.action_min.numel():
            raise ValueError(f"actions have {actions.shape[-1]} dims, the action range has {self.action_min.numel()}")
        relative = self.kinematics.relative_pose(self.unnormalize(actions.to(torch.float32)))
        translation_squared = (relative[..., :3, 3] - ref_translation).square().sum(-1)
        rotation_error = rotation_angle(ref_rotation.transpose(-1, -2) @ relative[..., :3, :3])
        energy = self.translation_weight * translation_squared + self.rotation_weight * rotation_error.square()
        return {"energy": energy, "translation_error": translation_squared.detach().sqrt(), "rotation_error": rotation_error}

    def forward(self, chunk: torch.Tensor, ref_translation: torch.Tensor, ref_rotation: torch.Tensor) -> torch.Tensor:
        """Energy ``(B,)`` of normalised chunks ``(B, H, D)``: the sum over the chunk's actions."""
        if chunk.ndim != 3:
            raise ValueError(f"expected a chunk (B, H, D), got shape {tuple(chunk.shape)}")
        return self.per_action(chunk, ref_translation, ref_rotation)["energy"].sum(-1)

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        for name in ("action_min", "action_max"):
            saved = state_dict.get(prefix + name)
            if saved is not None:
                setattr(self, name, torch.empty(saved.shape, dtype=torch.float32, device=getattr(self, name).device))
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)
