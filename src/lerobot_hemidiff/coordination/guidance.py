"""Coordination guidance (Eq. 9-11): at each reverse step, push the predicted noise along the energy gradient.

The sampler calls ``eps = guide(sample, eps, timestep)`` at every reverse step. The guide returns

    eps + lambda * sqrt(1 - alphabar_k) * clip(grad_x E(x_k))

with ``x_k`` the normalised noisy chunk. The sign is ``+``: with epsilon prediction ``eps`` enters every
update with a negative sign (the DDPM mean ``(x_k - beta_k / sqrt(1 - alphabar_k) * eps) / sqrt(alpha_k)``,
DDIM's ``x_0 = (x_k - sqrt(1 - alphabar_k) * eps) / sqrt(alphabar_k)``), so adding the energy gradient to
``eps`` moves the sample AGAINST the gradient, i.e. lowers E. (Eq. 9's ``eps_coord = -grad E`` read literally
as an addition to ``eps`` would raise E.) ``sqrt(1 - alphabar_k)`` converts a score into noise units
(``eps = -sqrt(1 - alphabar_k) * score``): this is classifier guidance with the log-likelihood
``-lambda * E``. The gradient goes through forward kinematics only: it is taken w.r.t. a detached copy of
the sample, never through the denoising networks. ``lambda = 0`` returns ``eps`` itself (the same object),
so sampling is exactly the unguided one.

With ``prediction_type="sample"`` the networks predict the clean chunk ``x_0`` instead; the guide applies the same
shift in noise units and returns the ``x_0`` it implies, ``x_0 - lambda * (1 - alphabar_k) / sqrt(alphabar_k) *
clip(grad_x E)`` (from ``x_0 = (x_k - sqrt(1 - alphabar_k) * eps) / sqrt(alphabar_k)``), so the sampler takes
the same step either way.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import torch
from diffusers.schedulers.scheduling_utils import SchedulerMixin
from torch import nn

from ..configuration_hemidiff import COORDINATION_MODES
from .energy import CoordinationEnergy, min_max_normalize
from .kinematics import (
    DEFAULT_LEFT_ARM,
    DEFAULT_RIGHT_ARM,
    ArmChain,
    BimanualKinematics,
    load_robot_description,
)
from .reference import DemonstrationReference, load_episodes


@dataclass
class GuidanceRecord:
    """Energy of the chunk at one guided reverse step, before that step's guidance."""

    timestep: int
    """The scheduler timestep (diffusion step k)."""
    energy: torch.Tensor
    """``(B,)`` coordination energy of the noisy sample at that step."""
    grad_norm: torch.Tensor
    """``(B,)`` norm of the energy gradient before clipping."""


@dataclass
class ChunkGuide:
    """The guidance callable for one action chunk: ``eps = guide(sample, eps, timestep)``.

    ``history`` holds one :class:`GuidanceRecord` per guided step (first = noisiest); :meth:`energy`
    evaluates E on any sample (e.g. the final denoised chunk).
    """

    energy_fn: CoordinationEnergy
    """The coordination energy."""
    ref_translation: torch.Tensor
    """``(B, H, 3)`` reference translation per action of the chunk."""
    ref_rotation: torch.Tensor
    """``(B, H, 3, 3)`` reference rotation per action of the chunk."""
    scheduler: SchedulerMixin
    """The diffusers scheduler (DDPM or DDIM) the sampler steps with; read at each call, so its
    ``set_timesteps`` may come after the guide is made."""
    last_k_steps: int | None
    """Guide only the last ``k`` of the scheduler's timesteps; ``None`` guides all."""
    coordination_lambda: float
    """Guidance strength lambda."""
    grad_clip_norm: float | None
    """Per-chunk clip on the energy gradient's norm; ``None`` for no clipping."""
    history: list[GuidanceRecord] = field(default_factory=list)
    """Energy at each guided step, in call order."""

    def energy(self, sample: torch.Tensor) -> torch.Tensor:
        """Coordination energy ``(B,)`` of a normalised chunk ``(B, H, D)`` (no gradient)."""
        with torch.no_grad():
            return self.energy_fn(sample, self.ref_translation, self.ref_rotation)

    def is_guided(self, timestep: int) -> bool:
        """Whether guidance applies at ``timestep`` (one of the scheduler's last ``k`` timesteps)."""
        if self.last_k_steps is None:
            return True
        return timestep in {int(t) for t in self.scheduler.timesteps[-self.last_k_steps :]}

    def __call__(self, sample: torch.Tensor, eps: torch.Tensor, timestep: int | torch.Tensor) -> torch.Tensor:
        """The guided model output at ``timestep``: noise (epsilon prediction) or clean chunk (sample prediction)."""
        step = int(timestep)
        if self.coordination_lambda == 0 or not self.is_guided(step):
            return eps
        if sample.shape[:2] != self.ref_translation.shape[:2]:
            raise ValueError(
                f"sample {tuple(sample.shape)} does not match the guide's chunk {tuple(self.ref_translation.shape[:2])}"
            )
        # Samplers run under no_grad or inference_mode (lerobot-eval): leave both for the FK gradient; clones
        # turn inference tensors into ordinary ones autograd may save.
        with torch.inference_mode(False), torch.enable_grad():
            x = sample.detach().to(torch.float32).clone().requires_grad_(True)
            energy = self.energy_fn(x, self.ref_translation.clone(), self.ref_rotation.clone())
            (grad,) = torch.autograd.grad(energy.sum(), x)
        grad_norm = grad.flatten(1).norm(dim=-1)
        self.history.append(GuidanceRecord(step, energy.detach(), grad_norm))
        if self.grad_clip_norm is not None:
            factor = (self.grad_clip_norm / grad_norm.clamp_min(1e-12)).clamp(max=1.0)
            grad = grad * factor.view(-1, *([1] * (grad.ndim - 1)))
        alphabar = float(self.scheduler.alphas_cumprod[step])
        shift = self.coordination_lambda * (1.0 - alphabar) ** 0.5 * grad  # in noise units
        if self.scheduler.config.prediction_type == "sample":
            shift = -shift * ((1.0 - alphabar) / alphabar) ** 0.5
        return eps + shift.to(eps.dtype)


class CoordinationGuidance(nn.Module):
    """Holds the energy and the reference (both in the checkpoint) and prepares one chunk's guide.

    Args:
        energy: the coordination energy (kinematics + action range + weights).
        reference: the demonstrations' reference relative pose per episode step.
        coordination_lambda: guidance strength lambda (0 = unguided, exactly).
        grad_clip_norm: clip on each chunk's energy-gradient norm (over all its actions and dims) before
            scaling; ``None`` disables clipping.
        last_k_steps: guide only the last ``k`` reverse steps (the least noisy); ``None`` guides every step.
        mode: ``"time"`` (reference at the episode step since reset) or ``"proprio"`` (the demonstration
            step whose mean proprioception is nearest to the current one).
    """

    def __init__(
        self,
        energy: CoordinationEnergy,
        reference: DemonstrationReference,
        coordination_lambda: float = 1.0,
        grad_clip_norm: float | None = 100.0,
        last_k_steps: int | None = None,
        mode: str = "time",
    ):
        super().__init__()
        if coordination_lambda < 0:
            raise ValueError(f"coordination_lambda must be >= 0, got {coordination_lambda}")
        if grad_clip_norm is not None and grad_clip_norm <= 0:
            raise ValueError(f"coordination grad clip must be > 0 or None, got {grad_clip_norm}")
        if last_k_steps is not None and last_k_steps < 1:
            raise ValueError(f"coordination last_k_steps must be >= 1 or None, got {last_k_steps}")
        if mode not in COORDINATION_MODES:
            raise ValueError(f"coordination_mode must be one of {COORDINATION_MODES}, got {mode!r}")
        self.energy, self.reference = energy, reference
        self.coordination_lambda, self.grad_clip_norm = float(coordination_lambda), grad_clip_norm
        self.last_k_steps, self.mode = last_k_steps, mode

    @classmethod
    def build(
        cls,
        robot_description: str | Path | None = None,
        left: ArmChain = DEFAULT_LEFT_ARM,
        right: ArmChain = DEFAULT_RIGHT_ARM,
        weights: tuple[float, float] = (1000.0, 50.0),
        coordination_lambda: float = 1.0,
        grad_clip_norm: float | None = 100.0,
        last_k_steps: int | None = None,
        mode: str = "time",
        window: int = 5,
        dataset=None,
        action_stats: dict | None = None,
        state_stats: dict | None = None,
    ) -> CoordinationGuidance:
        """Everything from configuration values, as a policy builds it.

        Args:
            robot_description: MJCF/URDF path, or ``None`` for the packaged robot (:func:`load_robot_description`).
            left, right: the arms' chains and action dims.
            weights: ``(translation, rotation)`` energy weights.
            coordination_lambda, grad_clip_norm, last_k_steps, mode: see the class.
            window: the reference's sliding window ``W_ref`` (odd).
            dataset: the training dataset (root path, ``LeRobotDatasetMetadata`` or ``LeRobotDataset``) the
                reference is computed from; ``None`` leaves it empty, to be filled by a checkpoint.
            action_stats: ``{"min", "max"}`` of ``action`` (the dataset stats); ``None``: from a checkpoint.
            state_stats: ``{"min", "max"}`` of ``observation.state``; when given, the reference's mean
                proprioception is stored min-max normalised, so ``proprio`` mode takes the normalised state
                the policy sees; otherwise it takes the raw state.
        """
        kinematics = BimanualKinematics(load_robot_description(robot_description), left, right)
        action_min, action_max = (None, None) if action_stats is None else (action_stats["min"], action_stats["max"])
        energy = CoordinationEnergy(kinematics, action_min, action_max, *weights)
        reference = DemonstrationReference()
        if dataset is not None:
            actions, states = load_episodes(dataset)
            if state_stats is not None:
                low, high = (torch.as_tensor(state_stats[k], dtype=torch.float32) for k in ("min", "max"))
                states = [min_max_normalize(torch.as_tensor(s), low, high) for s in states]
            reference = DemonstrationReference.from_episodes(kinematics, actions, states, window)
        return cls(energy, reference, coordination_lambda, grad_clip_norm, last_k_steps, mode)

    def chunk_steps(
        self,
        horizon: int,
        current_step: torch.Tensor | None = None,
        proprio: torch.Tensor | None = None,
        current_action_index: int = 0,
    ) -> torch.Tensor:
        """Episode step ``(B, H)`` of each action of the chunk.

        ``time`` mode takes ``current_step`` ``(B,)`` (steps since ``reset()``); ``proprio`` mode takes the
        current proprioception ``(B, D)``, in the space the reference's states were given in (normalised when
        built with ``state_stats``), and uses the matched demonstration step. Action
        ``h`` of the chunk gets ``step + h - current_action_index``, where ``current_action_index`` is the
        chunk index of the action taken at the current step (``n_obs_steps - 1`` in LeRobot's diffusion
        layout). Steps before 0 or past the demonstrations' end are clamped by the reference.
        """
        if self.mode == "time":
            if current_step is None:
                raise ValueError("coordination_mode 'time' needs current_step (episode steps since reset), got None")
            step = torch.as_tensor(current_step).reshape(-1)
        else:
            if proprio is None:
                raise ValueError("coordination_mode 'proprio' needs the current proprioception (B, D), got None")
            step = self.reference.match_phase(proprio)
        offsets = torch.arange(horizon, device=step.device) - current_action_index
        return step.to(torch.long).unsqueeze(-1) + offsets

    def chunk_guide(
        self,
        scheduler,
        horizon: int,
        current_step: torch.Tensor | None = None,
        proprio: torch.Tensor | None = None,
        current_action_index: int = 0,
    ) -> ChunkGuide:
        """The guide for one chunk, for a diffusers scheduler with epsilon or sample prediction; see
        :meth:`chunk_steps` for the other arguments."""
        if scheduler.config.prediction_type not in ("epsilon", "sample"):
            raise ValueError(
                f"coordination guidance is defined for epsilon or sample prediction; the scheduler predicts "
                f"{scheduler.config.prediction_type!r}"
            )
        ref_translation, ref_rotation = self.reference.at_steps(
            self.chunk_steps(horizon, current_step, proprio, current_action_index)
        )
        return ChunkGuide(
            energy_fn=self.energy,
            ref_translation=ref_translation,
            ref_rotation=ref_rotation,
            scheduler=scheduler,
            last_k_steps=self.last_k_steps,
            coordination_lambda=self.coordination_lambda,
            grad_clip_norm=self.grad_clip_norm,
        )
