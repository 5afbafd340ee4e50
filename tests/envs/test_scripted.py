"""Scripted experts: a few seeds per task succeed; expert API and errors."""

import gym_bimanual
import gymnasium as gym
import numpy as np
import pytest
from gym_bimanual.scripted import make_expert, rollout
from gym_bimanual.scripted.core import top_down


@pytest.mark.parametrize("task", list(gym_bimanual.TASKS))
def test_expert_succeeds_on_a_few_seeds(task):
    env = gym.make(f"gym_bimanual/{task}-v0", modalities=())
    results = [rollout(env, make_expert(env, np.random.default_rng(seed)), seed) for seed in (100, 101)]
    env.close()
    assert all(r.success for r in results), results
    assert all(r.stage == env.unwrapped.num_stages for r in results)


def test_expert_actions_are_valid_and_reset_restarts_the_plan():
    env = gym.make("gym_bimanual/LiftTray-v0", modalities=())
    expert = make_expert(env, np.random.default_rng(0))
    obs, _ = env.reset(seed=0)
    for _ in range(5):
        action = expert(obs)
        assert action.shape == (14,) and action.dtype == np.float32
        assert env.action_space.contains(action)
        obs, *_ = env.step(action)
    # After reset the expert acts exactly as a freshly built one whose generator is in the same state.
    rng = np.random.default_rng()
    rng.bit_generator.state = expert.rng.bit_generator.state
    expert.reset()
    assert expert.index == -1
    fresh_env = gym.make("gym_bimanual/LiftTray-v0", modalities=())
    fresh = make_expert(fresh_env, rng)
    obs, fresh_obs = env.reset(seed=1)[0], fresh_env.reset(seed=1)[0]
    for _ in range(15):
        action, fresh_action = expert(obs), fresh(fresh_obs)
        np.testing.assert_array_equal(action, fresh_action)
        obs, fresh_obs = env.step(action)[0], fresh_env.step(fresh_action)[0]
    assert expert.phase == fresh.phase and expert.index == fresh.index
    env.close()
    fresh_env.close()


def test_same_seeds_give_the_same_demonstration():
    env = gym.make("gym_bimanual/Handover-v0", modalities=())
    actions = []
    for _ in range(2):
        expert = make_expert(env, np.random.default_rng(5))
        obs, _ = env.reset(seed=5)
        run = []
        for _ in range(20):
            run.append(expert(obs))
            obs, *_ = env.step(run[-1])
        actions.append(np.array(run))
    np.testing.assert_array_equal(actions[0], actions[1])


def test_top_down_rotation_points_fingers_down_and_keeps_the_closing_axis():
    R = top_down("left", np.pi / 2)
    np.testing.assert_allclose(R[:, 0], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(R[:, 1], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    tilted = top_down("right", np.pi / 2, tilt=0.3)
    assert tilted[0, 0] < 0  # right arm fingers lean away from its base (toward -x)


def test_make_expert_rejects_unknown_envs():
    with pytest.raises(ValueError, match="no scripted expert for CartPoleEnv"):
        make_expert(gym.make("CartPole-v1"), np.random.default_rng(0))


@pytest.mark.parametrize("difficulty", ["medium", "hard"])
@pytest.mark.parametrize("task", list(gym_bimanual.TASKS))
def test_expert_succeeds_at_medium_and_hard(task, difficulty):
    env = gym.make(f"gym_bimanual/{task}-v0", modalities=(), difficulty=difficulty)
    result = rollout(env, make_expert(env, np.random.default_rng(0)), 0)
    env.close()
    assert result.success and result.stage == env.unwrapped.num_stages, result
