"""HemiDiff policy: modality experts composed at the noise level by an asymmetric router (LeRobot policy class).

Data path of one action chunk: processor (normalise) -> each expert's encoder, once per chunk -> router weights per
arm, once per chunk -> for every denoising step: all experts' U-Nets, composition with the arm masks (Eq. 10-11),
optional guidance (the coordination energy), scheduler step (Eq. 12) -> postprocessor (unnormalise) -> action queue.

Training (one `lerobot-train` run): every expert learns from its own denoising loss on the shared noisy sample; the
router learns from the loss of the composed noise with the experts' predictions and features detached, so no gradient
crosses from one expert to another or from the router to an expert.

The module's annotations are evaluated at definition time (no `from __future__ import annotations`): LeRobot reads
`inspect.signature(HemiDiffPolicy.__init__).parameters["config"].annotation` as a class.
"""

import copy
import logging
import re
import time
from collections import deque

import torch
from huggingface_hub import ModelCard
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import ACTION, OBS_STATE
from safetensors.torch import load_file
from torch import Tensor, nn

from .composition import arm_masks, check_some_expert, compose_noise
from .configuration_hemidiff import HemiDiffConfig
from .coordination import ArmChain, ChunkGuide, CoordinationGuidance
from .corruptions import BatchCorruptions, keys_by_modality
from .ema import ema_decay, ema_update
from .experts import ModalityExpert
from .experts.conditioning import use_dataset_stats
from .experts.ensemble import ExpertEnsemble
from .modalities import table_row
from .normalization import guard_stats
from .router import Router
from .sampling import Guide, make_noise_scheduler, reverse_diffusion

logger = logging.getLogger(__name__)


class HemiDiffModel(nn.Module):
    """The experts, the router and the arm masks (everything the EMA copy averages)."""

    def __init__(self, config: HemiDiffConfig):
        super().__init__()
        self.experts = nn.ModuleList(ModalityExpert(spec, config) for spec in config.experts)
        self.router = Router(
            config.router_mode,
            [expert.encoder.output_dim for expert in self.experts],
            hidden_dim=config.router_hidden_dim,
            fixed_weights=config.router_fixed_weights,
        )
        self.register_buffer("arm_masks", arm_masks(config.left_arm_dims, config.right_arm_dims, config.action_dim))
        # Batched evaluation of all U-Nets (a plain attribute: no parameters of its own, not in the state dict).
        self.ensemble = ExpertEnsemble(self.experts)
        # expert_noise through the batched ensemble instead of the loop (same values, differentiable); off by
        # default: training runs the experts one after another (docs/performance.md compares the two).
        self.batch_experts = False

    def encode(self, batch: dict[str, Tensor]) -> tuple[list[Tensor], Tensor]:
        """Conditioning vectors of every expert and their availability (B, N) bool."""
        state = batch[OBS_STATE]
        conds = [expert.encoder(batch) for expert in self.experts]
        available = torch.stack(
            [expert.encoder.availability(batch, state.shape[0], state.device) for expert in self.experts], dim=1
        )
        return conds, available

    def expert_noise(self, noisy: Tensor, timesteps: Tensor, conds: list[Tensor]) -> Tensor:
        """Every expert's noise prediction, stacked (N, B, T, A): one expert after another, or batched when
        `batch_experts` is set (same values)."""
        if self.batch_experts:
            return self.ensemble.noise(noisy, timesteps, conds)
        return self.ensemble.loop(noisy, timesteps, conds)

    def composed_noise(self, noisy: Tensor, timesteps: Tensor, conds: list[Tensor], weights: tuple[Tensor, Tensor]):
        """eps = sum_i (w_L[i] M_L + w_R[i] M_R) eps_i (looped experts; the sampler uses the batched ensemble)."""
        return compose_noise(self.expert_noise(noisy, timesteps, conds), *weights, self.arm_masks)


def native_cpu_bf16() -> bool:
    """Whether oneDNN runs bf16 natively on this CPU (AVX-512 BF16 or AMX); elsewhere bf16 is emulated."""
    return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())


def check_amp_runs_natively(config: HemiDiffConfig) -> None:
    """Raise ValueError when `use_amp` asks for bf16 autocast on a CPU without native bf16, where every convolution
    and matmul runs emulated, many times slower than fp32 (`benchmarks/results/training_speed/`)."""
    if config.use_amp and torch.device(config.device or "cpu").type == "cpu" and not native_cpu_bf16():
        raise ValueError(
            f"--policy.use_amp=true asks for bf16 autocast on the CPU, but this CPU "
            f"({torch.backends.cpu.get_cpu_capability()}) has no native bf16 (no AVX-512 BF16 or AMX: "
            "torch.ops.mkldnn._is_mkldnn_bf16_supported() is False), so bf16 would run emulated, many times slower "
            "than fp32; set --policy.use_amp=false"
        )


def expert_cosine(expert_eps: Tensor) -> Tensor:
    """(N, N) cosine similarity between the N experts' predictions (N, B, horizon, action_dim), averaged over the
    batch: how much the experts agree (1 on the diagonal)."""
    flat = torch.nn.functional.normalize(expert_eps.flatten(2).float(), dim=-1)
    return torch.einsum("ibd,jbd->ij", flat, flat) / flat.shape[1]


class HemiDiffPolicy(PreTrainedPolicy):
    """Hemispheric Diffusion (HemiDiff) for bimanual manipulation."""

    config_class = HemiDiffConfig
    name = "hemidiff"

    def __init__(self, config: HemiDiffConfig, dataset_stats: dict | None = None, dataset_meta=None, **kwargs):
        super().__init__(config)
        config.validate_features()
        check_amp_runs_natively(config)
        self.config = config
        self.model = HemiDiffModel(config)
        use_dataset_stats(self.model, dataset_stats, config)
        if config.train_router_only:
            self.model.experts.requires_grad_(False)
        self.ema_model = copy.deepcopy(self.model).requires_grad_(False) if config.use_ema else None
        self.register_buffer("ema_updates", torch.zeros((), dtype=torch.long))
        self.noise_scheduler = make_noise_scheduler(config)
        self.coordination = build_coordination(config, dataset_stats, dataset_meta)
        self.corruptions = build_corruptions(config, dataset_stats)
        self.expert_names = [spec.name for spec in config.experts]
        self._warned_masked: set[str] = set()  # experts (and 'coordination') already warned about
        self.guide_factory = coordination_guide
        self.last_info: dict = {}
        self.reset()

    # ------------------------------------------------------------------ lerobot API
    def get_optim_params(self) -> list:
        params = [p for p in self.model.parameters() if p.requires_grad]
        if not params:
            raise ValueError(
                f"`train_router_only=true` with the single expert {self.expert_names}: a router over one expert has "
                "no parameters (its weight is 1), so there is nothing to train; set --policy.train_router_only=false."
            )
        return params

    def reset(self) -> None:
        """Clear observation and action queues and the episode step counter (call on env.reset())."""
        keys = [OBS_STATE, *sorted({k for spec in self.config.experts for k in spec.input_keys})]
        self._queues = {key: deque(maxlen=self.config.n_obs_steps) for key in keys}
        self._queues[ACTION] = deque(maxlen=self.config.n_action_steps)
        self._episode_step = 0

    def update(self) -> None:
        """Update the EMA weights after an optimiser step (lerobot-train calls this)."""
        if self.ema_model is None:
            return
        decay = ema_decay(int(self.ema_updates), self.config.ema_power, self.config.ema_max_decay)
        if self.config.train_router_only:  # frozen experts keep their (averaged) sampling weights
            ema_update(self.ema_model.router, self.model.router, decay)
        else:
            ema_update(self.ema_model, self.model, decay)
        self.ema_updates += 1

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
        """Training loss: sum of every expert's own denoising loss + the router's composed-noise loss."""
        losses, weights = self.compute_losses(batch)
        info = {f"loss_{name}": value.item() for name, value in losses.items()}
        for arm, w in zip(("left", "right"), weights, strict=True):
            for i, name in enumerate(self.expert_names):
                info[f"router_w_{arm}_{name}"] = w[:, i].mean().item()
        return torch.stack(list(losses.values())).sum(), info

    def compute_losses(self, batch: dict[str, Tensor]) -> tuple[dict[str, Tensor], tuple[Tensor, Tensor]]:
        """Each expert's denoising loss (keyed by expert name) and the router's loss (key `router`) on one shared
        noisy sample, plus the router weights. An expert's loss only counts samples that carry its modality; the
        router sees the experts' features and predictions detached. With `train_router_only`, those come from the
        frozen experts the policy samples with (the EMA copy when there is one), so that the router learns the
        weights of the experts it will weigh. In training mode, `router_corruptions` (router-only training) corrupt
        the observations first."""
        self._check_state(batch)
        experts = self.ema_model if self.config.train_router_only and self.ema_model is not None else self.model
        if self.training and self.corruptions is not None:
            batch, _ = self.corruptions(batch)
        actions = batch[ACTION]
        batch_size = actions.shape[0]
        with torch.set_grad_enabled(torch.is_grad_enabled() and not self.config.train_router_only):
            # LeRobot diffusion's order of random draws (the encoders' random crop, the noise, the timesteps), so
            # that a single RGB expert trains exactly as LeRobot's DiffusionPolicy from the same seed.
            conds, available = experts.encode(batch)
            noise = torch.randn_like(actions)
            timesteps = torch.randint(
                0, self.noise_scheduler.config.num_train_timesteps, (batch_size,), device=actions.device
            )
            noisy = self.noise_scheduler.add_noise(actions, noise, timesteps)
            expert_eps = experts.expert_noise(noisy, timesteps, conds)

        valid = torch.ones(actions.shape[:2], dtype=actions.dtype, device=actions.device)
        if self.config.do_mask_loss_for_padding and f"{ACTION}_is_pad" in batch:
            valid = (~batch[f"{ACTION}_is_pad"]).to(actions.dtype)

        target = noise if self.config.prediction_type == "epsilon" else actions
        losses = {
            name: _masked_mse(expert_eps[i], target, valid * available[:, i, None])
            for i, name in enumerate(self.expert_names)
            if not self.config.train_router_only
        }
        weights = self.model.router([c.detach() for c in conds], self._router_training_mask(available))
        composed = compose_noise(expert_eps.detach(), *weights, self.model.arm_masks)
        losses["router"] = _masked_mse(composed, target, valid)
        return losses, weights

    @torch.no_grad()
    def predict_action_chunk(
        self, batch: dict[str, Tensor], noise: Tensor | None = None, generator: torch.Generator | None = None
    ) -> Tensor:
        """Denoise one chunk: (B, n_action_steps, action_dim) normalised actions.

        `batch` holds observations (B, n_obs_steps, ...). Deterministic given `noise` (DDPM's per-step noise then
        comes from a generator seeded with 0 unless one is given). A modality missing from the batch or non-finite
        is masked (weight 0, others renormalised).
        """
        began = time.perf_counter()
        self._check_state(batch)
        model = self.ema_model if self.ema_model is not None else self.model
        state = batch[OBS_STATE]
        batch_size, device = state.shape[0], state.device

        conds, available = model.encode(batch)
        enabled = self._enabled_experts(device)
        self._warn_masked(available & enabled)
        weights = model.router(conds, available, enabled)

        shape = (batch_size, self.config.horizon, self.config.action_dim)
        if noise is None:
            noise = torch.randn(shape, device=device, generator=generator)
        elif tuple(noise.shape) != shape:
            raise ValueError(f"`noise` must have shape {shape}, got {tuple(noise.shape)}.")
        elif generator is None:
            generator = torch.Generator(device=device).manual_seed(0)

        self.noise_scheduler.set_timesteps(
            self.config.num_inference_steps or self.config.num_train_timesteps, device=device
        )
        # All experts' U-Nets in one batched computation per step; time embeddings and FiLM terms once per chunk.
        denoiser = model.ensemble.prepare_chunk(conds, self.noise_scheduler.timesteps)

        cosines: list[Tensor] = []

        def predict_noise(sample: Tensor, t: Tensor) -> Tensor:
            expert_eps = denoiser.at(sample, t)
            cosines.append(expert_cosine(expert_eps))
            return compose_noise(expert_eps, *weights, model.arm_masks)

        guide = self.guide_factory(self, batch)
        actions = reverse_diffusion(self.noise_scheduler, predict_noise, noise, generator=generator, guide=guide)
        self.last_info = {
            "router_weights_left": weights[0].detach().cpu(),
            "router_weights_right": weights[1].detach().cpu(),
            "expert_names": list(self.expert_names),
        }
        if cosines:  # empty only when a caller's scheduler has no reverse steps
            self.last_info["expert_cosine"] = torch.stack(cosines).mean(0).cpu()
        if isinstance(guide, ChunkGuide) and guide.history:
            self.last_info["coordination_energy_first_step"] = guide.history[0].energy.detach().cpu()
            self.last_info["coordination_energy_final"] = guide.energy(actions).detach().cpu()
        self.last_info["chunk_seconds"] = time.perf_counter() - began  # a new dict per chunk (lerobot_hemidiff.workflows.rollout)
        start = self.config.n_obs_steps - 1
        return actions[:, start : start + self.config.n_action_steps]

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], noise: Tensor | None = None) -> Tensor:
        """One action per call; a new chunk is denoised every `n_action_steps` calls (lerobot's DP scheme)."""
        batch = {k: v for k, v in batch.items() if k != ACTION}
        self._check_observation(batch)
        for key, queue in self._queues.items():
            if key == ACTION:
                continue
            if key in batch:
                while len(queue) < queue.maxlen - 1:
                    queue.append(batch[key])
                queue.append(batch[key])
            else:
                queue.clear()  # a modality that disappears is masked, never served stale
        if len(self._queues[ACTION]) == 0:
            stacked = {k: torch.stack(list(q), dim=1) for k, q in self._queues.items() if k != ACTION and len(q)}
            chunk = self.predict_action_chunk(stacked, noise=noise)
            self._queues[ACTION].extend(chunk.transpose(0, 1))
        self._episode_step += 1
        return self._queues[ACTION].popleft()

    # ------------------------------------------------------------------ helpers
    def _check_observation(self, batch: dict[str, Tensor]) -> None:
        """Refuse an env observation (B, *shape) that cannot feed the trained policy: a key whose shape differs from
        the training features or that is not floating point, a non-finite `observation.state`, or keys missing for
        every expert (a key only some experts need masks those experts). Called before the queues change."""
        _require_state(batch)
        features = self.config.input_features
        for key in self._queues:
            if key == ACTION or key not in batch:
                continue
            trained, given = tuple(features[key].shape), tuple(batch[key].shape[1:])
            if given != trained:
                raise ValueError(f"observation key {key!r}: the policy was trained on shape {trained}, "
                                 f"the env gives {given} (batch shape {tuple(batch[key].shape)}).")
            if not torch.is_floating_point(batch[key]):
                raise ValueError(f"observation key {key!r} must be floating point as in training, "
                                 f"got {batch[key].dtype}.")
        _check_finite_state(batch[OBS_STATE])
        experts = self.config.experts
        if not any(table_row(spec.modality).combines_sensors or all(k in batch for k in spec.input_keys)
                   for spec in experts):
            missing = sorted({k for spec in experts for k in spec.input_keys if k not in batch})
            raise ValueError(f"missing observation key(s) {missing} that every expert needs (experts "
                             f"{self.expert_names}); the env gives {sorted(batch)}.")

    def _check_state(self, batch: dict[str, Tensor]) -> None:
        """Refuse a batch (B, n_obs_steps, ...) whose `observation.state` is missing, mis-shaped or non-finite."""
        state = _require_state(batch)
        expected = (self.config.n_obs_steps, *self.config.robot_state_feature.shape)
        if tuple(state.shape[1:]) != expected:
            raise ValueError(f"{OBS_STATE!r} must have shape (B, {', '.join(map(str, expected))}), got {tuple(state.shape)}.")
        _check_finite_state(state)

    def _enabled_experts(self, device: torch.device) -> Tensor:
        disabled = set(self.config.disabled_modalities)
        return torch.tensor(
            [spec.name not in disabled and spec.modality not in disabled for spec in self.config.experts],
            device=device,
        )

    def _router_training_mask(self, available: Tensor) -> Tensor:
        """Random modality dropout for the router's loss, keeping at least one available expert per sample."""
        p = self.config.router_modality_dropout
        if not self.training or p <= 0 or available.shape[1] < 2:
            return available
        dropped = available & ~(torch.rand(available.shape, device=available.device) < p)
        return torch.where(dropped.any(dim=1, keepdim=True), dropped, available)

    def _warn_masked(self, available: Tensor) -> None:
        check_some_expert(
            available, f" for some sample; experts: {self.expert_names}, disabled: {self.config.disabled_modalities}"
        )
        for i, name in enumerate(self.expert_names):
            if not bool(available[:, i].all()) and name not in self._warned_masked:
                self._warned_masked.add(name)
                logger.warning("HemiDiff: expert %r masked (modality missing, non-finite or disabled).", name)

    # ------------------------------------------------------------------ checkpoints
    @classmethod
    def _load_as_safetensor(cls, model: "HemiDiffPolicy", model_file: str, map_location: str, strict: bool):
        """Load every weight, refusing a checkpoint with missing, unexpected or mis-shaped tensors."""
        try:
            state = load_file(model_file, device=str(map_location) if map_location else "cpu")
        except Exception as err:  # safetensors raises several types for truncated or corrupt files
            raise ValueError(f"Cannot read HemiDiff checkpoint {model_file}: {err}") from err
        model.coordination.energy.kinematics.check_description(state, "coordination.energy.kinematics.")
        expected = model.state_dict()
        # A router without parameters (uniform or fixed weights asked for at evaluation, or a single expert, whose
        # checkpoints from before routers over one expert had no MLP hold one): the checkpoint's router is dropped.
        if not any(ROUTER_WEIGHT.search(k) for k in expected):
            unused = [k for k in state if ROUTER_WEIGHT.search(k)]
            if unused:
                logger.info("HemiDiff: router_mode=%s over %d expert(s) has no parameters; the checkpoint's trained "
                            "router (%d tensors) is not used.", model.config.router_mode, len(model.expert_names),
                            len(unused))
                state = {k: v for k, v in state.items() if k not in unused}
        check_state_dict(expected, state, model_file)
        model.load_state_dict(state, strict=True)
        return model

    def generate_model_card(self, *args, **kwargs) -> ModelCard:
        card = super().generate_model_card(*args, **kwargs)
        card.text += "\n" + describe_experts(self.config)
        return card


def build_coordination(config: HemiDiffConfig, dataset_stats: dict | None, dataset_meta) -> CoordinationGuidance:
    """The coordination energy expert: FK from the robot description, the action range the processor uses, and
    (when training from a dataset) the demonstrations' reference; a checkpoint fills what is not given here."""
    stats = guard_stats(dataset_stats, config.normalization_min_range, config.normalization_min_std) or {}
    return CoordinationGuidance.build(
        robot_description=config.robot_description,
        left=ArmChain(*config.left_arm_chain, tuple(config.left_arm_joint_dims)),
        right=ArmChain(*config.right_arm_chain, tuple(config.right_arm_joint_dims)),
        weights=tuple(config.coordination_weights),
        coordination_lambda=config.coordination_lambda,
        grad_clip_norm=config.coordination_grad_clip,
        last_k_steps=config.coordination_last_k_steps,
        mode=config.coordination_mode,
        window=config.coordination_window,
        dataset=dataset_meta,
        action_stats=stats.get(ACTION),
        state_stats=stats.get(OBS_STATE),
    )


def build_corruptions(config: HemiDiffConfig, dataset_stats: dict | None) -> BatchCorruptions | None:
    """The router's training corruptions (None when `router_corruptions` is empty), mapped to the sensors' units
    with the statistics the processor normalises with."""
    if not config.router_corruptions:
        return None
    return BatchCorruptions(
        config.router_corruptions,
        config.router_corruption_prob,
        keys_by_modality(config.experts, config.input_features),
        config.input_features,
        config.normalization_mapping,
        guard_stats(dataset_stats, config.normalization_min_range, config.normalization_min_std),
    )


def coordination_guide(policy: HemiDiffPolicy, batch: dict[str, Tensor]) -> Guide | None:
    """The default guidance seam: the coordination energy's guide for this chunk (None when lambda = 0)."""
    config = policy.config
    if config.coordination_lambda == 0:
        return None
    coordination = policy.coordination
    if len(coordination.reference) == 0 or coordination.energy.action_min.numel() == 0:
        if "coordination" not in policy._warned_masked:
            policy._warned_masked.add("coordination")
            logger.warning("HemiDiff: coordination guidance skipped: the policy was built without a training dataset "
                           "(no demonstration reference or action statistics) and loaded no checkpoint holding them.")
        return None
    state = batch[OBS_STATE]
    return policy.coordination.chunk_guide(
        policy.noise_scheduler,
        config.horizon,
        current_step=torch.full((state.shape[0],), policy._episode_step, device=state.device),
        proprio=state[:, -1],
        current_action_index=config.n_obs_steps - 1,
    )


def describe_experts(config: HemiDiffConfig) -> str:
    """A Markdown section naming the experts, their modalities and keys, the router and the arm layout."""
    lines = [
        "## HemiDiff experts",
        "",
        (
            f"Router: `{config.router_mode}`; left arm dims {config.left_arm_dims}, right arm dims "
            f"{config.right_arm_dims}; scheduler {config.noise_scheduler_type} ({config.num_train_timesteps} steps)."
        ),
        "",
        "| expert | modality | observation keys (+ observation.state) |",
        "|---|---|---|",
    ]
    lines += [
        f"| {spec.name} | {spec.modality} | {', '.join(spec.input_keys) or '-'} |" for spec in config.experts
    ]
    return "\n".join(lines) + "\n"


ROUTER_WEIGHT = re.compile(r"(^|\.)router\.")
"""Names of the router MLP's tensors in a state dict (`model.router.*`, `ema_model.router.*`)."""
DATA_DERIVED_BUFFERS = ("coordination.reference.", "coordination.energy.action_")
"""Buffers computed from a training dataset: a checkpoint's values (and sizes) replace those of a new dataset."""


def check_state_dict(expected: dict[str, Tensor], loaded: dict[str, Tensor], source: str) -> None:
    """Raise ValueError naming missing, unexpected and mis-shaped tensors of a checkpoint."""
    missing = sorted(set(expected) - set(loaded))
    unexpected = sorted(set(loaded) - set(expected))
    mis_shaped = sorted(
        f"{k} (checkpoint {tuple(loaded[k].shape)}, model {tuple(expected[k].shape)})"
        for k in set(expected) & set(loaded)
        if loaded[k].shape != expected[k].shape and not k.startswith(DATA_DERIVED_BUFFERS)
    )
    problems = []
    for label, names in (("missing", missing), ("unexpected", unexpected), ("mis-shaped", mis_shaped)):
        if names:
            shown = ", ".join(names[:8]) + (f", ... ({len(names)} in all)" if len(names) > 8 else "")
            problems.append(f"{label}: {shown}")
    if problems:
        raise ValueError(f"Checkpoint {source} does not match the HemiDiff config: " + "; ".join(problems))


def _require_state(batch: dict[str, Tensor]) -> Tensor:
    if OBS_STATE not in batch:
        raise ValueError(f"Missing observation key {OBS_STATE!r}: every HemiDiff expert needs proprioception.")
    return batch[OBS_STATE]


def _check_finite_state(state: Tensor) -> None:
    if not bool(torch.isfinite(state).all()):
        raise ValueError(f"{OBS_STATE!r} contains NaN or infinite values.")


def _masked_mse(prediction: Tensor, target: Tensor, weight: Tensor) -> Tensor:
    """Mean squared error over (B, T, A) with a (B, T) weight, averaged over weighted elements."""
    squared = (prediction - target).pow(2).mean(dim=-1)
    return (squared * weight).sum() / weight.sum().clamp_min(1.0)
