"""All experts' U-Nets as one batched computation per denoising step, with a loop fallback.

Every residual block of lerobot's `DiffusionConditionalUnet1d` is FiLM-conditioned on
`Linear(Mish(cat(step_embedding(t), global_cond)))`. The ensemble concatenates the FiLM Linear layers of all blocks of
one expert into one matrix and zero-pads their global-conditioning input columns to the largest expert's size (exact:
padded columns multiply zeros), so the FiLM terms of all experts and blocks are two batched matmuls.
`prepare_chunk` computes them for every timestep of a schedule once per chunk (global_cond is constant over a chunk);
each denoising step then runs only the convolutions. The convolutions of all experts run as batched matmuls over an
expert dimension, channels last, walking lerobot's modules with their own weights (`torch.func.vmap` over
`functional_call` would turn each convolution into a grouped convolution; docs/performance.md compares the two).
Stacked weights are cached, keyed on the parameters' identity, storage and in-place version counters, so optimiser
and EMA updates (in place) and `load_state_dict` refresh them; while gradients are needed they are stacked afresh
(differentiable) at every call.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from lerobot.policies.diffusion.modeling_diffusion import (
    DiffusionConditionalResidualBlock1d,
)
from torch import Tensor, nn


def residual_blocks(unet: nn.Module) -> list[DiffusionConditionalResidualBlock1d]:
    """The U-Net's FiLM residual blocks in the order its forward pass uses them."""
    blocks = [b for down in unet.down_modules for b in down[:2]] + list(unet.mid_modules)
    return blocks + [b for up in unet.up_modules for b in up[:2]]


def _film_layer(block: DiffusionConditionalResidualBlock1d) -> nn.Linear:
    return block.cond_encoder[1]


def _signature(unet: nn.Module) -> tuple:
    """What must match for U-Nets to be batched: parameter names and shapes (FiLM input sizes excepted), the
    module types, FiLM scale modulation and GroupNorm settings."""
    shapes = tuple(
        (
            name,
            tuple(p.shape[:1]) if name.endswith("cond_encoder.1.weight") else tuple(p.shape),
        )
        for name, p in unet.named_parameters()
    )
    types = tuple(type(m).__name__ for m in unet.modules())
    norms = tuple((m.num_groups, m.eps) for m in unet.modules() if isinstance(m, nn.GroupNorm))
    scales = tuple(b.use_film_scale_modulation for b in residual_blocks(unet))
    return shapes, types, norms, scales


def _conv_weights(convs: list[nn.Module]) -> dict:
    """Stacked Conv1d (or ConvTranspose1d, as the equivalent Conv1d) weights as (N, C_in * k, C_out) matmuls."""
    conv = convs[0]
    if isinstance(conv, nn.ConvTranspose1d):  # == Conv1d over the zero-dilated input with the flipped kernel
        weight = torch.stack([c.weight.flip(-1).transpose(0, 1) for c in convs])
        dilate, padding = conv.stride[0], conv.kernel_size[0] - 1 - conv.padding[0]
        stride = 1
    else:
        weight = torch.stack([c.weight for c in convs])
        dilate, padding, stride = 1, conv.padding[0], conv.stride[0]
    n, c_out, c_in, k = weight.shape
    return {
        "weight": weight.reshape(n, c_out, c_in * k).transpose(1, 2),
        "bias": torch.stack([c.bias for c in convs]),
        "kernel": k,
        "stride": stride,
        "padding": padding,
        "dilate": dilate,
    }


def _conv(x: Tensor, p: dict) -> Tensor:
    """Batched 1D convolution, channels last: (N, B, T, C_in) -> (N, B, T', C_out)."""
    if p["dilate"] > 1:
        n, b, t, c = x.shape
        spread = x.new_zeros(n, b, (t - 1) * p["dilate"] + 1, c)
        spread[:, :, :: p["dilate"]] = x
        x = spread
    x = F.pad(x, (0, 0, p["padding"], p["padding"])).unfold(2, p["kernel"], p["stride"])  # (N, B, T', C_in, k)
    n, b, t = x.shape[:3]
    return torch.baddbmm(p["bias"][:, None], x.reshape(n, b * t, -1), p["weight"]).view(n, b, t, -1)


def _norm_weights(norms: list[nn.GroupNorm]) -> dict:
    return {
        "weight": torch.stack([m.weight for m in norms]),
        "bias": torch.stack([m.bias for m in norms]),
        "groups": norms[0].num_groups,
        "eps": norms[0].eps,
    }


def _conv_block(x: Tensor, p: dict) -> Tensor:
    """lerobot's DiffusionConv1dBlock (Conv1d -> GroupNorm -> Mish), batched, channels last."""
    x = _conv(x, p["conv"])
    n, b, t, c = x.shape
    groups = x.view(n, b, t, p["norm"]["groups"], -1)
    var, mean = torch.var_mean(groups, dim=(2, 4), keepdim=True, correction=0)
    x = ((groups - mean) * torch.rsqrt(var + p["norm"]["eps"])).view(n, b, t, c)
    return F.mish(torch.addcmul(p["norm"]["bias"][:, None, None], x, p["norm"]["weight"][:, None, None]))


def _conv_block_weights(blocks: list[nn.Module]) -> dict:
    return {
        "conv": _conv_weights([b.block[0] for b in blocks]),
        "norm": _norm_weights([b.block[1] for b in blocks]),
    }


def _residual_weights(blocks: list[DiffusionConditionalResidualBlock1d]) -> dict:
    residual = blocks[0].residual_conv
    return {
        "conv1": _conv_block_weights([b.conv1 for b in blocks]),
        "conv2": _conv_block_weights([b.conv2 for b in blocks]),
        "residual": None if isinstance(residual, nn.Identity) else _conv_weights([b.residual_conv for b in blocks]),
        "channels": blocks[0].out_channels,
        "scale": blocks[0].use_film_scale_modulation,
    }


def _residual(x: Tensor, p: dict, film: Tensor) -> Tensor:
    """lerobot's DiffusionConditionalResidualBlock1d with its FiLM terms given (N, B, F_block)."""
    out = _conv_block(x, p["conv1"])
    if p["scale"]:
        out = torch.addcmul(film[:, :, None, p["channels"] :], out, film[:, :, None, : p["channels"]])
    else:
        out = out + film[:, :, None]
    out = _conv_block(out, p["conv2"])
    return out + (x if p["residual"] is None else _conv(x, p["residual"]))


class ChunkDenoiser:
    """The experts' noise predictions at the steps of one chunk's schedule, FiLM terms precomputed.

    `__call__(sample (B, T, A), step_index) -> (N, B, T, A)`; `at(sample, t)` takes a timestep of the schedule.
    """

    def __init__(self, ensemble: ExpertEnsemble, conds: list[Tensor], timesteps: Tensor):
        self.ensemble, self.conds = ensemble, conds
        self.timesteps = timesteps.reshape(-1)
        self.index = {int(t): i for i, t in enumerate(self.timesteps.tolist())}
        if ensemble.batched:
            self.stacked = ensemble.stacked()
            self.film = ensemble.film(self.stacked, self.timesteps, conds)  # (N, S, B, F)

    def __call__(self, sample: Tensor, step_index: int) -> Tensor:
        if not self.ensemble.batched:
            t = self.timesteps[step_index].to(sample.device).expand(sample.shape[0])
            return self.ensemble.loop(sample, t, self.conds)
        return self.ensemble.convolve(self.stacked, sample, self.film[:, step_index])

    def at(self, sample: Tensor, timestep: Tensor | int) -> Tensor:
        """Predictions at `timestep` (one of the schedule's timesteps)."""
        return self(sample, self.index[int(timestep)])


class ExpertEnsemble:
    """Batched evaluation of a ModuleList of ModalityExperts' U-Nets; holds no parameters of its own.

    `batched` is True when the U-Nets share one architecture (FiLM input sizes may differ);
    otherwise every call loops over the experts. `compile=True` wraps the per-step convolutions in `torch.compile`.
    """

    def __init__(self, experts: nn.ModuleList, compile: bool = False):
        self.experts = experts
        unets = [e.unet for e in experts]
        self.batched = len({_signature(u) for u in unets}) == 1
        self.embed_dim = unets[0].diffusion_step_encoder[0].dim
        self.cond_dims = [_film_layer(residual_blocks(u)[0]).in_features - self.embed_dim for u in unets]
        self._cache_key: tuple | None = None
        self._cache: dict | None = None
        self._convolve = torch.compile(self._convolve_eager, dynamic=False) if compile else self._convolve_eager

    # ------------------------------------------------------------------ public API
    def noise(self, noisy: Tensor, timesteps: Tensor, conds: list[Tensor]) -> Tensor:
        """(B, T, A), (B,), N x (B, D_i) -> every expert's noise prediction (N, B, T, A); differentiable."""
        if not self.batched or self._checkpointing():
            return self.loop(noisy, timesteps, conds)
        stacked = self.stacked()
        return self.convolve(stacked, noisy, self.film(stacked, timesteps, conds, per_sample=True))

    def prepare_chunk(self, conds: list[Tensor], timesteps: Tensor) -> ChunkDenoiser:
        """A denoiser for one chunk: conditioning N x (B, D_i), the schedule's timesteps (S,)."""
        return ChunkDenoiser(self, conds, timesteps)

    def loop(self, noisy: Tensor, timesteps: Tensor, conds: list[Tensor]) -> Tensor:
        """The reference path: one expert after another (N, B, T, A)."""
        return torch.stack([e(noisy, timesteps, c) for e, c in zip(self.experts, conds, strict=True)])

    # ------------------------------------------------------------------ batched internals
    def stacked(self) -> dict:
        """Stacked weights: fresh and differentiable while gradients are needed, else cached."""
        params = [p for e in self.experts for p in e.unet.parameters()]
        if torch.is_grad_enabled() and any(p.requires_grad for p in params):
            return self._stack()
        key = tuple((id(p), p.data_ptr(), p._version) for p in params)
        if key != self._cache_key:
            with torch.no_grad():
                self._cache = self._stack()
            self._cache_key = key
        return self._cache

    def _stack(self) -> dict:
        unets = [e.unet for e in self.experts]
        width = max(self.cond_dims)
        film_weight, film_bias = [], []
        for unet, dim in zip(unets, self.cond_dims, strict=True):
            layers = [_film_layer(b) for b in residual_blocks(unet)]
            film_weight.append(F.pad(torch.cat([layer.weight for layer in layers]), (0, width - dim)))
            film_bias.append(torch.cat([layer.bias for layer in layers]))
        steps = [u.diffusion_step_encoder for u in unets]
        final = [u.final_conv for u in unets]
        return {
            "step": [
                (
                    torch.stack([s[i].weight for s in steps]),
                    torch.stack([s[i].bias for s in steps]),
                )
                for i in (1, 3)
            ],
            "film_weight": torch.stack(film_weight).transpose(1, 2),  # (N, E + max D_i, F)
            "film_bias": torch.stack(film_bias),
            "film_widths": [_film_layer(b).out_features for b in residual_blocks(unets[0])],
            "blocks": [_residual_weights(list(bs)) for bs in zip(*(residual_blocks(u) for u in unets), strict=True)],
            "down": [
                None if isinstance(ms[0], nn.Identity) else _conv_weights(list(ms))
                for ms in zip(*([d[2] for d in u.down_modules] for u in unets), strict=True)
            ],
            "up": [
                None if isinstance(ms[0], nn.Identity) else _conv_weights(list(ms))
                for ms in zip(*([d[2] for d in u.up_modules] for u in unets), strict=True)
            ],
            "n_mid": len(unets[0].mid_modules),
            "final": (
                _conv_block_weights([f[0] for f in final]),
                _conv_weights([f[1] for f in final]),
            ),
        }

    def film(
        self,
        stacked: dict,
        timesteps: Tensor,
        conds: list[Tensor],
        per_sample: bool = False,
    ) -> Tensor:
        """FiLM terms of every block: (N, B, F) for per-sample timesteps (B,), else (N, S, B, F) for S steps."""
        width = max(self.cond_dims)
        cond = torch.stack([F.pad(c, (0, width - c.shape[-1])) for c in conds])  # (N, B, max D_i)
        embed = self.experts[0].unet.diffusion_step_encoder[0](timesteps.to(cond.device))  # (S, E) sinusoidal
        (w1, b1), (w2, b2) = stacked["step"]
        hidden = F.mish(torch.baddbmm(b1[:, None], embed.expand(len(conds), -1, -1), w1.transpose(1, 2)))
        embed = torch.baddbmm(b2[:, None], hidden, w2.transpose(1, 2))  # (N, S, E)
        weight = stacked["film_weight"]
        step_term = torch.bmm(F.mish(embed), weight[:, : self.embed_dim])
        cond_term = torch.baddbmm(stacked["film_bias"][:, None], F.mish(cond), weight[:, self.embed_dim :])
        return step_term + cond_term if per_sample else step_term[:, :, None] + cond_term[:, None]

    def convolve(self, stacked: dict, sample: Tensor, film: Tensor) -> Tensor:
        """The convolutions of every expert at one step: (B, T, A), FiLM (N, B, F) -> (N, B, T, A)."""
        return self._convolve(stacked, sample, film)

    @staticmethod
    def _convolve_eager(stacked: dict, sample: Tensor, film: Tensor) -> Tensor:
        films = iter(torch.split(film, stacked["film_widths"], dim=-1))
        blocks = iter(stacked["blocks"])
        x = sample.expand(film.shape[0], -1, -1, -1)
        skips = []
        for down in stacked["down"]:
            x = _residual(_residual(x, next(blocks), next(films)), next(blocks), next(films))
            skips.append(x)
            x = x if down is None else _conv(x, down)
        for _ in range(stacked["n_mid"]):
            x = _residual(x, next(blocks), next(films))
        for up in stacked["up"]:
            x = torch.cat((x, skips.pop()), dim=-1)
            x = _residual(_residual(x, next(blocks), next(films)), next(blocks), next(films))
            x = x if up is None else _conv(x, up)
        block, head = stacked["final"]
        return _conv(_conv_block(x, block), head)

    def _checkpointing(self) -> bool:
        return any(e.unet.config.gradient_checkpointing and e.unet.training for e in self.experts)
