"""The reverse diffusion loop shared by every composition (Eq. 12), with a seam for guidance.

`predict_noise(sample, t)` returns the composed noise of all experts; `guide(sample, eps, t)` (the coordination energy,
optional) returns the noise to use instead. The scheduler (diffusers DDPM, DDIM or DPM-Solver++) performs the update.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from diffusers.schedulers.scheduling_ddim import DDIMScheduler
from diffusers.schedulers.scheduling_ddpm import DDPMScheduler
from diffusers.schedulers.scheduling_dpmsolver_multistep import (
    DPMSolverMultistepScheduler,
)
from torch import Tensor

from .configuration_hemidiff import HemiDiffConfig

NoisePredictor = Callable[[Tensor, Tensor], Tensor]
Guide = Callable[[Tensor, Tensor, Tensor], Tensor]


NoiseScheduler = DDPMScheduler | DDIMScheduler | DPMSolverMultistepScheduler


def make_noise_scheduler(config: HemiDiffConfig) -> NoiseScheduler:
    """The scheduler described by the config (one schedule shared by every expert; any of them samples the same
    trained model). DPM-Solver++ clips its x0 estimate to [-1, 1] through diffusers' thresholding at ratio 1 (the
    config requires `clip_sample_range` 1 for it)."""
    schedule = dict(
        num_train_timesteps=config.num_train_timesteps,
        beta_start=config.beta_start,
        beta_end=config.beta_end,
        beta_schedule=config.beta_schedule,
        prediction_type=config.prediction_type,
    )
    if config.noise_scheduler_type == "DPMSolver":
        return DPMSolverMultistepScheduler(
            **schedule, algorithm_type="dpmsolver++", solver_order=2, thresholding=config.clip_sample,
            dynamic_thresholding_ratio=1.0, sample_max_value=config.clip_sample_range,
        )
    scheduler_cls = DDPMScheduler if config.noise_scheduler_type == "DDPM" else DDIMScheduler
    return scheduler_cls(**schedule, clip_sample=config.clip_sample, clip_sample_range=config.clip_sample_range)


def reverse_diffusion(
    scheduler: NoiseScheduler,
    predict_noise: NoisePredictor,
    noise: Tensor,
    generator: torch.Generator | None = None,
    guide: Guide | None = None,
) -> Tensor:
    """Denoise `noise` (B, T, A) over the scheduler's timesteps (call `scheduler.set_timesteps` first); returns the
    clean normalised actions."""
    sample = noise
    for t in scheduler.timesteps:
        eps = predict_noise(sample, t)
        if guide is not None:
            eps = guide(sample, eps, t)
        sample = scheduler.step(eps, t, sample, generator=generator).prev_sample
    return sample
