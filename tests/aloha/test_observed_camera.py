"""`benchmarks.aloha_eval`'s gym-aloha task draws only the `top` camera, and the env returns what it returns
without that: the same image, state, reward and success at every step."""

import numpy as np

from benchmarks import aloha_eval
from gym_aloha.tasks.sim import BimanualViperXTask
from lerobot_hemidiff.aloha import scripted, tasks

TASK = "AlohaTransferCube-v0"


def rollout(env, actions):
    obs, _ = env.reset(seed=3)
    out = [obs]
    for action in actions:
        obs, reward, terminated, _, info = env.step(action)
        out.append({**obs, "reward": reward, "terminated": terminated, "success": info["is_success"]})
    return out


def test_rendering_only_the_observed_camera_returns_the_same_observations(monkeypatch):
    probe = tasks.make_env(TASK)
    expert = scripted.make_expert(TASK, probe, np.random.default_rng(3))
    with tasks.without_rendering(probe):
        obs, _ = probe.reset(seed=3)
        actions = []
        for _ in range(6):
            actions.append(expert(obs))
            obs, *_ = probe.step(actions[-1])
    full = rollout(tasks.make_env(TASK), actions)
    renders = []
    monkeypatch.setattr(BimanualViperXTask, "get_observation", aloha_eval.observed_camera_only)
    original = tasks.physics_of(probe).__class__.render
    monkeypatch.setattr(tasks.physics_of(probe).__class__, "render",
                        lambda self, *a, **k: renders.append(k.get("camera_id")) or original(self, *a, **k))
    top_only = rollout(tasks.make_env(TASK), actions)
    assert set(renders) == {"top"} and len(renders) == len(actions) + 1  # one render per reset and step
    for a, b in zip(full, top_only, strict=True):
        assert a.keys() == b.keys()
        assert np.array_equal(a["pixels"]["top"], b["pixels"]["top"])
        assert np.array_equal(a["agent_pos"], b["agent_pos"])
        assert all(a[k] == b[k] for k in ("reward", "terminated", "success") if k in a)
