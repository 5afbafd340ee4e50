"""In-process HemiDiff diagnostics: per-arm router weights over an episode and agreement between experts' noise."""

from __future__ import annotations

import itertools
from pathlib import Path


def rollout_diagnostics(checkpoint: Path, protocol: dict, task: str, difficulty: str, seed: int) -> dict:
    """One episode of `task` with a HemiDiff checkpoint: router weights per chunk and pairwise cosine similarity
    of the experts' noise predictions (same noisy chunk, timesteps spread over the schedule) per chunk."""
    import gym_bimanual  # noqa: F401  (registers the tasks)
    import gymnasium as gym
    import numpy as np
    import torch
    from lerobot.envs.utils import preprocess_observation
    from lerobot.policies.factory import make_pre_post_processors

    from lerobot_hemidiff.modeling_hemidiff import HemiDiffPolicy

    policy = HemiDiffPolicy.from_pretrained(checkpoint).eval()
    pre, post = make_pre_post_processors(policy.config, pretrained_path=str(checkpoint))
    s, e = protocol["sensors"], protocol["eval"]
    kwargs = {"max_episode_steps": e["episode_length"]} if e.get("episode_length") else {}
    env = gym.make(
        f"gym_bimanual/{task}",
        modalities=tuple(s["modalities"]),
        cameras=tuple(s["cameras"]),
        image_size=tuple(s["image_size"]),
        num_points=s["num_points"],
        difficulty=difficulty,
        **kwargs,
    )
    model = policy.ema_model if policy.ema_model is not None else policy.model
    generator = torch.Generator().manual_seed(seed)
    chunks: list[dict] = []
    predict = policy.predict_action_chunk

    def recording_predict(batch, **kw):
        actions = predict(batch, **kw)
        conds, _ = model.encode(batch)
        size = batch["observation.state"].shape[0]
        noisy = torch.randn(size, policy.config.horizon, policy.config.action_dim, generator=generator)
        steps = policy.config.num_train_timesteps
        cosines = {}
        for t in (steps // 10, steps // 2, steps - 1):
            eps = model.expert_noise(noisy, torch.full((size,), t, dtype=torch.long), conds).flatten(2)
            for i, j in itertools.combinations(range(len(eps)), 2):
                key = f"{policy.expert_names[i]}|{policy.expert_names[j]}"
                cos = torch.nn.functional.cosine_similarity(eps[i], eps[j], dim=-1).mean().item()
                cosines.setdefault(key, []).append(cos)
        chunks.append(
            {
                "step": len(chunks) * policy.config.n_action_steps,
                "left": policy.last_info["router_weights_left"][0].tolist(),
                "right": policy.last_info["router_weights_right"][0].tolist(),
                "cosine": {k: float(np.mean(v)) for k, v in cosines.items()},
            }
        )
        return actions

    policy.predict_action_chunk = recording_predict
    obs, info = env.reset(seed=seed)
    policy.reset()
    done = False
    with torch.no_grad():
        while not done:
            batch = {
                k: ({c: v[None] for c, v in val.items()} if isinstance(val, dict) else val[None])
                for k, val in obs.items()
            }
            action = post(policy.select_action(pre(preprocess_observation(batch))))
            obs, _, terminated, truncated, info = env.step(action[0].numpy().astype(np.float32))
            done = terminated or truncated
    env.close()
    names = list(policy.expert_names)
    mean = {
        arm: dict(zip(names, np.mean([c[arm] for c in chunks], axis=0).tolist(), strict=True))
        for arm in ("left", "right")
    }
    cosine = {k: float(np.mean([c["cosine"][k] for c in chunks])) for k in chunks[0]["cosine"]} if chunks else {}
    return {
        "task": task,
        "seed": seed,
        "success": bool(info["is_success"]),
        "expert_names": names,
        "router_weights_mean": mean,
        "expert_cosine_mean": cosine,
        "chunks": chunks,
    }
