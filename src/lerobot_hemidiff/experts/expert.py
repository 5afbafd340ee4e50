"""A modality expert: its conditioning encoder and a full conditional 1D U-Net (lerobot's Diffusion Policy U-Net)
that predicts the noise of the whole bimanual action chunk (Eq. 5)."""

from __future__ import annotations

from lerobot.policies.diffusion.modeling_diffusion import DiffusionConditionalUnet1d
from torch import Tensor, nn

from ..configuration_hemidiff import ExpertSpec, HemiDiffConfig
from .conditioning import ConditionEncoder


class ModalityExpert(nn.Module):
    """eps_i(a_k, k, c_i) with c_i = f_enc_i(m_i, p)."""

    def __init__(self, spec: ExpertSpec, config: HemiDiffConfig):
        super().__init__()
        self.name = spec.name
        self.modality = spec.modality
        self.encoder = ConditionEncoder(spec, config)
        self.unet = DiffusionConditionalUnet1d(config, global_cond_dim=self.encoder.output_dim)

    def forward(self, noisy_actions: Tensor, timesteps: Tensor, cond: Tensor) -> Tensor:
        """(B, T, A), (B,), (B, D) -> predicted noise (B, T, A)."""
        return self.unet(noisy_actions, timesteps, global_cond=cond)
