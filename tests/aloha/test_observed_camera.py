"""`benchmarks.aloha_eval`: gym-aloha's task draws only the `top` camera, and the env returns what it returns without
that (the same image, state, reward and success at every step); at another size LeRobot's config asks for, `top` is
drawn at that size and the observation space says so."""

import gymnasium as gym
import numpy as np
import pytest
from gym_aloha.tasks.sim import BimanualViperXTask
from lerobot.envs.configs import AlohaEnv

from benchmarks import aloha_eval
from lerobot_hemidiff.aloha import scripted, tasks

TASK = "AlohaTransferCube-v0"


def rollout(env, actions):
    obs, _ = env.reset(seed=3)
    out = [obs]
    for action in actions:
        obs, reward, terminated, _, info = env.step(action)
        out.append({**obs, "reward": reward, "terminated": terminated, "success": info["is_success"]})
    return out


@pytest.fixture(scope="module")
def actions():
    """Six scripted actions from seed 3."""
    probe = tasks.make_env(TASK)
    expert = scripted.make_expert(TASK, probe, np.random.default_rng(3))
    with tasks.without_rendering(probe):
        obs, _ = probe.reset(seed=3)
        out = []
        for _ in range(6):
            out.append(expert(obs))
            obs, *_ = probe.step(out[-1])
    return out


def test_rendering_only_the_observed_camera_returns_the_same_observations(monkeypatch, actions):
    full = rollout(tasks.make_env(TASK), actions)
    renders = []
    monkeypatch.setattr(BimanualViperXTask, "get_observation", aloha_eval.observed_camera_only())
    env = tasks.make_env(TASK)
    physics_type = type(tasks.physics_of(env))
    render = physics_type.render
    monkeypatch.setattr(physics_type, "render",
                        lambda self, *a, **k: renders.append(k["camera_id"]) or render(self, *a, **k))
    top_only = rollout(env, actions)
    assert set(renders) == {"top"} and len(renders) == len(actions) + 1  # one render per reset and step
    for a, b in zip(full, top_only, strict=True):
        assert a.keys() == b.keys()
        assert np.array_equal(a["pixels"]["top"], b["pixels"]["top"])
        assert np.array_equal(a["agent_pos"], b["agent_pos"])
        assert all(a[k] == b[k] for k in ("reward", "terminated", "success") if k in a)


def test_the_observation_size_of_lerobots_config_reaches_gym_aloha(monkeypatch, actions):
    argv = ["--env.type=aloha", "--env.observation_height=120", "--env.observation_width=160", "--eval.n_episodes=1"]
    size = aloha_eval.observation_size(argv)
    assert size == (120, 160) and aloha_eval.observation_size(["--env.type=aloha"]) == tasks.IMAGE_SIZE
    assert aloha_eval.observation_size(tasks.size_flags(120, 160)) == size  # what benchmarks.aloha passes
    monkeypatch.setattr(BimanualViperXTask, "get_observation", aloha_eval.observed_camera_only(size))
    monkeypatch.setattr(AlohaEnv, "gym_kwargs", aloha_eval.with_observation_size(AlohaEnv.gym_kwargs))
    config = AlohaEnv(task=TASK, observation_height=120, observation_width=160)
    assert config.gym_kwargs["observation_height"] == 120 and config.gym_kwargs["max_episode_steps"] == 400
    env = gym.make(config.gym_id, **config.gym_kwargs)
    obs, _ = env.reset(seed=3)
    assert env.observation_space["pixels"]["top"].shape == obs["pixels"]["top"].shape == (120, 160, 3)
    obs, *_ = env.step(actions[0])
    assert np.array_equal(obs["pixels"]["top"], tasks.render_top(env, 120, 160))  # what the demos record at 120x160
