"""Closed-loop episodes through LeRobot's own evaluation loop (`lerobot.scripts.lerobot_eval.rollout`, what
`lerobot-eval` runs), with per-chunk records taken through public hooks only.

    setup = rollout.load(env_cfg, checkpoint, coordination_lambda=0.5)
    episode = rollout.episode(setup, seed=10_000, return_observations=True)
    episode.success, episode.steps, episode.chunks[0]["chunk_seconds"], episode.observations["observation.state"]
    setup.close()

Chunks: lerobot's rollout calls `predicted_latents_callback(policy)` after every `select_action`; HemiDiffPolicy
replaces its `last_info` dict each time it denoises a chunk (router weights, coordination energies, the chunk's
wall time `chunk_seconds`), so a new `last_info` object marks a new chunk. `on_chunk(policy, info)` sees each one
as it happens (e.g. to evaluate the experts on the same observation). Each episode seeds torch with its env seed
first, so settings compared on the same seeds start from the same diffusion noise.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class Setup:
    """A policy with its processors and one evaluation env, as lerobot-eval builds them."""

    env_cfg: object
    policy: object
    preprocessor: object
    postprocessor: object
    env_preprocessor: object
    env_postprocessor: object
    envs: dict
    env: object = field(init=False)

    def __post_init__(self):
        self.env = next(iter(next(iter(self.envs.values())).values()))

    def close(self) -> None:
        from lerobot.envs.utils import close_envs

        close_envs(self.envs)


@dataclass
class Episode:
    seed: int
    success: bool
    steps: int
    rewards: list[float]
    chunks: list[dict]
    observations: dict | None


def load(env_cfg, checkpoint: Path, device: str = "cpu", **policy_overrides) -> Setup:
    """The checkpoint's policy (config fields overridden by `policy_overrides`, which must exist) and one env."""
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.envs.factory import make_env, make_env_pre_post_processors
    from lerobot.policies.factory import make_policy, make_pre_post_processors

    policy_cfg = PreTrainedConfig.from_pretrained(checkpoint)
    for name, value in policy_overrides.items():
        if not hasattr(policy_cfg, name):
            raise ValueError(f"{type(policy_cfg).__name__} has no field {name!r}")
        setattr(policy_cfg, name, value)
    policy_cfg.pretrained_path, policy_cfg.device = checkpoint, device
    policy = make_policy(cfg=policy_cfg, env_cfg=env_cfg).eval()
    preprocessor, postprocessor = make_pre_post_processors(
        policy_cfg=policy_cfg, pretrained_path=checkpoint, preprocessor_overrides={"device_processor": {"device": device}}
    )
    env_pre, env_post = make_env_pre_post_processors(env_cfg=env_cfg, policy_cfg=policy_cfg)
    return Setup(env_cfg, policy, preprocessor, postprocessor, env_pre, env_post, make_env(env_cfg, n_envs=1))


class ChunkRecorder:
    """`predicted_latents_callback` for lerobot's rollout: keeps each new `policy.last_info` (one per chunk)."""

    def __init__(self, on_chunk: Callable[[object, dict], None] | None = None):
        self.chunks: list[dict] = []
        self.on_chunk = on_chunk
        self._last = None

    def __call__(self, policy) -> None:
        info = getattr(policy, "last_info", None)
        if info is None or info is self._last:
            return
        self._last = info
        self.chunks.append(info)
        if self.on_chunk is not None:
            self.on_chunk(policy, info)


def episode(setup: Setup, seed: int, return_observations: bool = False,
            on_chunk: Callable[[object, dict], None] | None = None,
            on_step: Callable[[object], None] | None = None) -> Episode:
    """One episode of lerobot-eval's loop from env seed `seed` (torch seeded with it too). `on_step(vector_env)`
    runs after the reset and after every step (lerobot's `render_callback`)."""
    import numpy as np
    import torch
    from lerobot.scripts.lerobot_eval import rollout

    recorder = ChunkRecorder(on_chunk)
    torch.manual_seed(seed)  # the same diffusion noise per episode for every setting (common random numbers)
    with torch.no_grad():
        out = rollout(setup.env, setup.policy, setup.env_preprocessor, setup.env_postprocessor, setup.preprocessor,
                      setup.postprocessor, seeds=[seed], return_observations=return_observations,
                      render_callback=on_step, predicted_latents_callback=recorder)
    done = out["done"][0].numpy()
    steps = int(np.argmax(done)) + 1 if done.any() else len(done)
    observations = None
    if return_observations:
        observations = {k: v[0, :steps] for k, v in out["observation"].items()}
    return Episode(seed, bool(out["success"][0].any()), steps, out["reward"][0, :steps].tolist(), recorder.chunks,
                   observations)
