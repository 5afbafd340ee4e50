"""Stepping a gym-aloha env without its renders gives the rendering env's qpos and rewards, step for step; the top
camera drawn by `render_top` is the image lerobot-eval's env returns."""

import numpy as np
import pytest

from lerobot_hemidiff.aloha import scripted, tasks

TASK = "AlohaTransferCube-v0"


@pytest.fixture(scope="module")
def expert_steps():
    """One successful scripted episode (seed 0), recorded without rendering."""
    env = tasks.make_env(TASK)
    steps = list(scripted.episode(env, scripted.make_expert(TASK, env, np.random.default_rng(0)), 0))
    assert steps[-1].success
    return steps


def test_stepping_without_rendering_gives_the_rendering_envs_qpos_and_rewards(expert_steps):
    plain, rendering = tasks.make_env(TASK), tasks.make_env(TASK)
    with tasks.without_rendering(plain):
        plain.reset(seed=0)
    rendering.reset(seed=0)
    last = len(expert_steps) - 1
    rendered = [k for k in range(len(expert_steps)) if k < 3 or k > last - 10]  # the start, and up to the success
    rewards = []
    for k, step in enumerate(expert_steps):
        with tasks.without_rendering(plain):
            _, reward, terminated, _, _ = plain.step(step.action)
        if k in rendered:
            obs, reward_r, terminated_r, _, _ = rendering.step(step.action)
            assert obs["pixels"]["top"].shape == (*tasks.IMAGE_SIZE, 3)
        else:  # the steps between: both skip rendering
            with tasks.without_rendering(rendering):
                _, reward_r, terminated_r, _, _ = rendering.step(step.action)
        assert np.array_equal(tasks.physics_of(plain).data.qpos, tasks.physics_of(rendering).data.qpos), k
        assert (reward, terminated) == (reward_r, terminated_r), k
        rewards.append(reward)
    assert rewards[-1] == 4 and rewards == [s.reward for s in expert_steps]


def test_render_top_is_the_image_the_env_returns(expert_steps):
    env = tasks.make_env(TASK)
    env.reset(seed=0)
    for step in expert_steps[:2]:
        obs, *_ = env.step(step.action)
    assert np.array_equal(tasks.render_top(env), obs["pixels"]["top"])


def test_rendering_resumes_after_the_block_and_blocks_do_not_nest():
    env = tasks.make_env(TASK)
    with tasks.without_rendering(env):
        obs, _ = env.reset(seed=0)
        assert obs["pixels"]["top"].shape == (0, 0, 3) and obs["agent_pos"].shape == (14,)
        with pytest.raises(RuntimeError, match="already active"):
            with tasks.without_rendering(env):
                pass
    obs, *_ = env.step(obs["agent_pos"].astype(np.float32))
    assert obs["pixels"]["top"].shape == (*tasks.IMAGE_SIZE, 3)
