"""The compared methods: LeRobot baselines, HemiDiff single experts, Feature Concat, HemiDiff and its ablations.

A method either trains its own checkpoint or evaluates another method's checkpoint with inference-time flags
(`evaluates`). HemiDiff's single experts, "w/o router" and "w/o coordination" are of the second kind: each expert
of a HemiDiff checkpoint is trained by its own denoising loss only (the router's loss sees the experts detached,
`HemiDiffPolicy.compute_losses`), so the checkpoint holds the single experts, and the router and the coordination
energy act at sampling time. Disabling the other experts, fixing uniform weights or setting lambda to 0 at
evaluation gives those rows on the same experts, and their comparison with HemiDiff is paired by construction.
A third kind retrains only the router of another method's checkpoint (`retrains_router_of`): "HemiDiff, router
retrained on corrupted observations" keeps the HemiDiff checkpoint's experts and fits its router again with the
protocol's `router_retraining` corruptions.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

from lerobot_hemidiff.modalities import SENSOR_MODALITIES


@dataclass(frozen=True)
class Method:
    """One row of the tables: a `lerobot-train --policy.type` plus its method-specific `--policy.*` flags, or an
    evaluation of another method's checkpoint."""

    label: str
    policy_type: str
    flags: tuple[str, ...] = ()
    """Training flags (`--policy.*`); for a HemiDiff method `{modalities}` stands for the protocol's sensors (a JSON
    list: lerobot-train with `--config_path` reads list fields only as JSON)."""
    modalities: tuple[str, ...] | None = None
    """Sensor modalities the policy reads (the evaluation env observes exactly these, plus what a perturbation
    needs); None: the protocol's sensors."""
    evaluates: str | None = None
    """Name of the method whose checkpoint this row evaluates (None: it trains its own)."""
    eval_flags: tuple[str, ...] = ()
    """`--policy.*` overrides at evaluation; `{others}` stands for the protocol's sensors other than `modalities` (a
    JSON list, as lerobot-eval reads list overrides of a `--policy.path`)."""
    environment_state: bool = False
    """The policy reads `observation.environment_state` (a copy of the robot state): LeRobot diffusion on the state."""
    retrains_router_of: str | None = None
    """Name of the method whose checkpoint this row's training starts from, experts frozen, training only the router
    (`--policy.train_router_only=true`) on observations corrupted by the protocol's `router_retraining.corruptions`
    (None: not such a row)."""


def _single_expert(m: str) -> Method:
    return Method(
        f"single expert: {m} (DP analog)",
        "hemidiff",
        modalities=(m,),
        evaluates="hemidiff",
        eval_flags=("--policy.disabled_modalities={others}", "--policy.coordination_lambda=0"),
    )


METHODS: dict[str, Method] = {
    "diffusion_blind": Method("DP (LeRobot diffusion, state only)", "diffusion", modalities=(), environment_state=True),
    "diffusion": Method("DP (LeRobot diffusion, RGB)", "diffusion", modalities=("rgb",)),
    "act": Method("ACT (LeRobot, RGB)", "act", modalities=("rgb",)),
    "vqbet": Method("VQ-BeT (LeRobot, RGB)", "vqbet", modalities=("rgb",)),
    **{f"expert_{m}": _single_expert(m) for m in SENSOR_MODALITIES},
    "feature_concat": Method(
        "Feature Concat", "hemidiff", ("--policy.modalities={modalities}", "--policy.feature_concat=true")
    ),
    "hemidiff": Method("HemiDiff (full)", "hemidiff", ("--policy.modalities={modalities}",)),
    "hemidiff_robust": Method("HemiDiff, router retrained on corrupted observations", "hemidiff",
                              retrains_router_of="hemidiff"),
    "no_router": Method(
        "w/o asymmetric router (uniform weights)", "hemidiff", evaluates="hemidiff",
        eval_flags=("--policy.router_mode=uniform",),
    ),
    "no_coordination": Method(
        "w/o coordination energy (lambda 0)", "hemidiff", evaluates="hemidiff",
        eval_flags=("--policy.coordination_lambda=0",),
    ),
}
"""Method name (as on the command line) -> definition; the order is the tables' row order. Feature Concat is
evaluated without coordination guidance, as the paper's baseline."""

SINGLE_EXPERTS = tuple(f"expert_{m}" for m in SENSOR_MODALITIES)
"""The single-modality rows the 'best single expert' target compares with."""


SAME_KIND_CORRUPTIONS = {
    "occlusion_patch": ("rgb_coarse_dropout",),
    "lighting": ("rgb_gamma",),
    "viewpoint_shift": ("rgb_affine",),
    "tactile_failure": ("tactile_dead_pad",),
    "drop_modality": (),
    "push": (),
}
"""Env perturbation kind (a key of `--env.perturbations`) -> the router corruptions
(`lerobot_hemidiff.corruptions.CORRUPTIONS`) of the same kind: what a router retrained on them has seen something
like (docs/robustness.md compares each pair). A perturbation with none is one no training saw."""


def trained_by(name: str) -> str:
    """The method whose training produces the checkpoint `name` is evaluated on."""
    return METHODS[name].evaluates or name


def built_on(name: str) -> str:
    """The method whose trained policy `name` runs: the checkpoint it evaluates, or the one whose router it retrains
    (same architecture, so the budget projects it at that method's probed rates)."""
    return METHODS[name].retrains_router_of or trained_by(name)


def same_kind_corruptions(perturbation: dict, corruptions: list[str]) -> list[str]:
    """Those of `corruptions` of the same kind as one of the env perturbations in `perturbation` (a protocol's
    `--env.perturbations` dict), per `SAME_KIND_CORRUPTIONS`."""
    unknown = sorted(set(perturbation) - set(SAME_KIND_CORRUPTIONS))
    if unknown:
        raise ValueError(f"perturbation kinds {unknown} are not in methods.SAME_KIND_CORRUPTIONS "
                         f"({sorted(SAME_KIND_CORRUPTIONS)}): add which router corruptions are of their kind")
    return [c for c in corruptions if any(c in SAME_KIND_CORRUPTIONS[kind] for kind in perturbation)]


def modalities_of(name: str, sensors: tuple[str, ...]) -> tuple[str, ...]:
    """The sensor modalities method `name` reads under a protocol whose sensors are `sensors`."""
    own = METHODS[name].modalities
    return tuple(sensors) if own is None else tuple(m for m in sensors if m in own)


def eval_flags(name: str, sensors: tuple[str, ...]) -> list[str]:
    """Method `name`'s evaluation-time `--policy.*` overrides under a protocol whose sensors are `sensors`."""
    others = json.dumps([m for m in sensors if m not in modalities_of(name, sensors)])
    return [f.format(others=others) for f in METHODS[name].eval_flags]
