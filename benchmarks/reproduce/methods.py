"""The compared methods: LeRobot baselines, HemiDiff single experts, Feature Concat, HemiDiff and its ablations."""

from __future__ import annotations

from dataclasses import dataclass

SENSORS = ("rgb", "pointcloud", "semantic", "tactile")
"""Sensor modalities every HemiDiff-family multimodal method uses (the robot state is always an input)."""


@dataclass(frozen=True)
class Method:
    """One row of the tables: a `lerobot-train --policy.type` plus its method-specific `--policy.*` flags."""

    label: str
    policy_type: str
    flags: tuple[str, ...]
    modalities: tuple[str, ...]
    """Sensor modalities the trained policy reads (the evaluation env observes exactly these, plus what a
    perturbation needs)."""


def _hemidiff(label: str, modalities: tuple[str, ...], *flags: str) -> Method:
    return Method(label, "hemidiff", (f"--policy.modalities=[{','.join(modalities)}]", *flags), modalities)


METHODS: dict[str, Method] = {
    "diffusion": Method("DP (LeRobot diffusion, RGB)", "diffusion", (), ("rgb",)),
    "act": Method("ACT (LeRobot, RGB)", "act", (), ("rgb",)),
    "vqbet": Method("VQ-BeT (LeRobot, RGB)", "vqbet", (), ("rgb",)),
    **{
        f"expert_{m}": _hemidiff(f"single expert: {m} (DP analog)", (m,), "--policy.coordination_lambda=0")
        for m in SENSORS
    },
    "feature_concat": _hemidiff(
        "Feature Concat", SENSORS, "--policy.feature_concat=true", "--policy.coordination_lambda=0"
    ),
    "hemidiff": _hemidiff("HemiDiff (full)", SENSORS),
    "no_router": _hemidiff("w/o asymmetric router", SENSORS, "--policy.router_mode=uniform"),
    "no_coordination": _hemidiff("w/o coordination energy", SENSORS, "--policy.coordination_lambda=0"),
    "no_experts": _hemidiff("w/o modality experts", SENSORS, "--policy.feature_concat=true"),
}
"""Method name (as on the command line) -> definition; the order is the tables' row order."""

SINGLE_EXPERTS = tuple(f"expert_{m}" for m in SENSORS)
"""The single-modality rows the 'best single expert' target compares with."""
