"""HemiDiff diagnostics over one episode: per-arm router weights and the experts' agreement, chunk by chunk.

Runs LeRobot's evaluation loop through `lerobot_hemidiff.workflows.router_trace`, which reads what the policy records per chunk
(`last_info`: router weights, `expert_cosine` = pairwise cosine of the experts' predictions along the chunk's reverse
diffusion).
"""

from __future__ import annotations

import json
from pathlib import Path

from . import records
from .cells import difficulty_arg


def env_config(protocol: dict, task: str, difficulty: str, perturbation: str | None):
    """The evaluation env of `task` as the protocol's cells evaluate HemiDiff (all sensors), optionally perturbed."""
    from lerobot_hemidiff.env_config import BimanualEnvConfig

    s, e = protocol["sensors"], protocol["eval"]
    level = difficulty_arg(protocol, task, difficulty)
    return BimanualEnvConfig(
        task=task,
        difficulty=json.loads(level) if level.startswith("{") else level,
        modalities=list(s["modalities"]),
        cameras=list(s["cameras"]),
        image_size=tuple(s["image_size"]),
        num_points=s["num_points"],
        episode_length=e.get("episode_length"),
        perturbations=protocol["robustness"]["perturbations"][perturbation] if perturbation else None,
    )


def rollout_diagnostics(
    checkpoint: Path, protocol: dict, task: str, difficulty: str, seed: int, perturbation: str | None = None
) -> dict:
    """One episode of `task` (env and torch seeded with `seed`) with a HemiDiff checkpoint: router weights per arm
    and the experts' pairwise agreement, per chunk and averaged over the episode (`router_trace.trace`), with the
    rollout's and the checkpoint's provenance (`records.cell`)."""
    from lerobot_hemidiff.workflows import router_trace

    span = records.Span()
    episode = router_trace.trace(env_config(protocol, task, difficulty, perturbation), checkpoint, seed)
    return {"task": task, "perturbation": perturbation, **episode, "provenance": records.cell(checkpoint, span)}
