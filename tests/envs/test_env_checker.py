"""Gymnasium's own conformance check on every task, state-only and with every sensor modality."""

import warnings

import gym_bimanual
import gymnasium as gym
import pytest
from gymnasium.utils.env_checker import check_env


@pytest.mark.parametrize("task", list(gym_bimanual.TASKS))
@pytest.mark.parametrize(
    "modalities", [(), ("rgb", "pointcloud", "tactile", "semantic")], ids=["state_only", "all_modalities"]
)
def test_check_env_passes(task, modalities):
    env = gym.make(f"gym_bimanual/{task}-v0", modalities=modalities, image_size=(48, 64), num_points=128)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*symmetric and normalized space.*")
        check_env(env.unwrapped)
    obs, _ = env.reset(seed=0)
    assert set(obs) == set(env.observation_space.spaces)
    if modalities:
        assert obs["pixels"]["top"].shape == (48, 64, 3) and obs["tactile"].shape == (16, 16, 4)
        assert obs["pointcloud"].shape == (128, 6) and obs["semantic"].shape[0] == 128
        assert env.render().shape == (48, 64, 3)
    env.close()


def test_missing_sensor_camera_modalities_need_cameras():
    with pytest.raises(ValueError, match="camera"):
        gym.make("gym_bimanual/LiftTray-v0", modalities=("rgb",), cameras=())
