"""A HemiDiff checkpoint's per-arm router weights over one closed-loop episode, chunk by chunk, and their plot (the
paper's Fig. 9): what `hemidiff-quickstart` prints and draws next to its rollout video, and what the paper-claims
benchmark's diagnostics report.

    episode = trace(env_cfg, checkpoint, seed=10_000)
    print(describe(episode))
    plot({"nominal": episode}, "router_weights.png", title="LiftTray-v0")
"""

from __future__ import annotations

import itertools
from pathlib import Path

from gym_bimanual.constants import ARMS

from lerobot_hemidiff.workflows import rollout


def trace(env_cfg, checkpoint: Path, seed: int, **policy_overrides) -> dict:
    """One episode of `env_cfg` from env seed `seed` (torch seeded with it, `rollout.episode`) with the HemiDiff at
    `checkpoint`. Per chunk: the control step it starts at, each arm's router weights (in `expert_names` order) and
    the experts' pairwise cosine agreement along its reverse diffusion; their means over the episode."""
    import numpy as np

    setup = rollout.load(env_cfg, checkpoint, **policy_overrides)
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
            **{arm: info[f"router_weights_{arm}"][0].tolist() for arm in ARMS},
            "cosine": {f"{names[a]}|{names[b]}": float(info["expert_cosine"][a, b]) for a, b in pairs},
        }
        for i, info in enumerate(episode.chunks)
    ]
    mean = {arm: dict(zip(names, np.mean([c[arm] for c in chunks], axis=0).tolist(), strict=True)) for arm in ARMS}
    cosine = {k: float(np.mean([c["cosine"][k] for c in chunks])) for k in chunks[0]["cosine"]}
    return {
        "seed": seed,
        "success": episode.success,
        "steps": episode.steps,
        "expert_names": names,
        "router_weights_mean": mean,
        "expert_cosine_mean": cosine,
        "chunks": chunks,
    }


def describe(episode: dict) -> str:
    """The episode's mean router weights, one line per arm, e.g. `left arm:  pointcloud 0.62  tactile 0.38`."""
    return "\n".join(
        f"{arm} arm: " + "  ".join(f"{name} {w:.2f}" for name, w in episode["router_weights_mean"][arm].items())
        for arm in ARMS
    )


def plot(cases: dict[str, dict], path: Path, title: str) -> None:
    """Router weight per expert against the control step, one row per case (e.g. nominal, occlusion), one column per
    arm, as a PNG at `path`. Needs matplotlib (the `bench` extra)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(cases), 2, figsize=(10, 3.2 * len(cases)), sharey=True, squeeze=False)
    for row, (case, episode) in zip(axes, cases.items(), strict=True):
        steps = [c["step"] for c in episode["chunks"]]
        for ax, arm in zip(row, ARMS, strict=True):
            for i, name in enumerate(episode["expert_names"]):
                ax.plot(steps, [c[arm][i] for c in episode["chunks"]], marker=".", label=name)
            ax.set_title(f"{arm} arm, {case} (seed {episode['seed']}, success: {episode['success']})")
            ax.set_xlabel("control step (chunk start)")
        row[0].set_ylabel("router weight")
    axes[0][1].legend()
    fig.suptitle(f"HemiDiff router weights per chunk, {title}")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
