"""The reverse diffusion loop shared by every composition (Eq. 12), with a seam for guidance.

`predict_noise(sample, t)` returns the composed noise of all experts; `guide(sample, eps, t)` (the coordination energy,
optional) returns the noise to use instead. The scheduler (diffusers DDPM or DDIM) performs the update.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from diffusers.schedulers.scheduling_ddim import DDIMScheduler
from diffusers.schedulers.scheduling_ddpm import DDPMScheduler
from torch import Tensor

from .configuration_hemidiff import HemiDiffConfig

NoisePredictor = Callable[[Tensor, Tensor], Tensor]
Guide = Callable[[Tensor, Tensor, Tensor], Tensor]


def make_noise_scheduler(config: HemiDiffConfig) -> DDPMScheduler | DDIMScheduler:
    """The DDPM or DDIM scheduler described by the config (one schedule shared by every expert)."""
    scheduler_cls = DDPMScheduler if config.noise_scheduler_type == "DDPM" else DDIMScheduler
    return scheduler_cls(
        num_train_timesteps=config.num_train_timesteps,
        beta_start=config.beta_start,
        beta_end=config.beta_end,
        beta_schedule=config.beta_schedule,
        clip_sample=config.clip_sample,
        clip_sample_range=config.clip_sample_range,
        prediction_type=config.prediction_type,
    )


def reverse_diffusion(
    scheduler: DDPMScheduler | DDIMScheduler,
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
