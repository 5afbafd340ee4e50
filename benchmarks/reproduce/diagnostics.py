"""HemiDiff diagnostics over one episode: per-arm router weights and the experts' agreement, chunk by chunk.

Runs LeRobot's evaluation loop through `benchmarks.rollout` and reads what the policy records per chunk
(`last_info`: router weights, `expert_cosine` = pairwise cosine of the experts' predictions along the chunk's reverse
diffusion).
"""

from __future__ import annotations

import itertools
import json
from pathlib import Path

from .. import rollout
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
    and the experts' pairwise agreement, per chunk and averaged over the episode."""
    import numpy as np

    setup = rollout.load(env_config(protocol, task, difficulty, perturbation), checkpoint)
    try:
        episode = rollout.episode(setup, seed=seed)
        names = list(setup.policy.expert_names)
        steps = setup.policy.config.n_action_steps
    finally:
        setup.close()
    pairs = list(itertools.combinations(range(len(names)), 2))
    chunks = [
        {
            "step": i * steps,
            "left": info["router_weights_left"][0].tolist(),
            "right": info["router_weights_right"][0].tolist(),
            "cosine": {f"{names[a]}|{names[b]}": float(info["expert_cosine"][a, b]) for a, b in pairs},
        }
        for i, info in enumerate(episode.chunks)
    ]
    mean = {
        arm: dict(zip(names, np.mean([c[arm] for c in chunks], axis=0).tolist(), strict=True))
        for arm in ("left", "right")
    }
    cosine = {k: float(np.mean([c["cosine"][k] for c in chunks])) for k in chunks[0]["cosine"]} if chunks else {}
    return {
        "task": task,
        "seed": seed,
        "perturbation": perturbation,
        "success": episode.success,
        "expert_names": names,
        "router_weights_mean": mean,
        "expert_cosine_mean": cosine,
        "chunks": chunks,
    }
