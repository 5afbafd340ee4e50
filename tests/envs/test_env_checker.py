"""Gymnasium's own conformance check on every task, state-only and with every sensor modality."""

import warnings

import gym_bimanual
import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env


@pytest.mark.parametrize("task", list(gym_bimanual.TASKS))
@pytest.mark.parametrize(
    "modalities", [(), ("rgb", "pointcloud", "tactile", "semantic")], ids=["state_only", "all_modalities"]
)
def test_check_env_passes(task, modalities):
    env = gym.make(
        f"gym_bimanual/{task}-v0", modalities=modalities, image_size=(48, 64), num_points=128, render_size=(60, 80)
    )
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*symmetric and normalized space.*")
        check_env(env.unwrapped)
    obs, _ = env.reset(seed=0)
    assert set(obs) == set(env.observation_space.spaces)
    if modalities:
        assert obs["pixels"]["top"].shape == (48, 64, 3) and obs["tactile"].shape == (16, 16, 4)
        assert obs["pointcloud"].shape == (128, 6) and obs["semantic"].shape[0] == 128
    frame = env.render()  # the render camera at render_size, whatever the observed images' size
    assert frame.shape == (60, 80, 3) and frame.dtype == np.uint8 and frame.std() > 0
    env.close()


def test_missing_sensor_camera_modalities_need_cameras():
    with pytest.raises(ValueError, match="camera"):
        gym.make("gym_bimanual/LiftTray-v0", modalities=("rgb",), cameras=())


def test_render_size_beyond_the_default_buffer_and_observation_images_unchanged():
    env = gym.make("gym_bimanual/LiftTray-v0", modalities=("rgb",), cameras=("top",), render_size=(720, 960))
    obs, _ = env.reset(seed=0)
    assert env.render().shape == (720, 960, 3)
    obs, *_ = env.step(env.unwrapped.joint_positions().astype(np.float32))
    assert obs["pixels"]["top"].shape == (96, 128, 3)  # the policy camera keeps image_size
    env.close()
    with pytest.raises(ValueError, match="render_size"):
        gym.make("gym_bimanual/LiftTray-v0", modalities=(), render_size=(0, 640))
