"""`environment_state`: a copy of the robot state, observed by the env and recorded by hemidiff-demos, so that
LeRobot's `diffusion` (which needs an image or an environment state) can run blind."""

import os

import torch

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from lerobot.configs import FeatureType
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.envs.factory import make_env
from lerobot.envs.utils import env_to_policy_features, preprocess_observation

from lerobot_hemidiff.cli.demos import main
from lerobot_hemidiff.env_config import BimanualEnvConfig


def test_env_observes_a_copy_of_the_state_as_environment_state():
    cfg = BimanualEnvConfig(modalities=[], environment_state=True)
    features = env_to_policy_features(cfg)
    assert (features["observation.environment_state"].type, tuple(features["observation.environment_state"].shape)) == (
        FeatureType.ENV,
        (14,),
    )
    assert "observation.environment_state" not in env_to_policy_features(BimanualEnvConfig(modalities=[]))
    envs = make_env(cfg, n_envs=1)
    vec = next(iter(envs.values()))[0]
    obs, _ = vec.reset(seed=3)
    obs, *_ = vec.step(vec.action_space.sample())
    batch = preprocess_observation(obs)
    vec.close()
    assert torch.equal(batch["observation.environment_state"], batch["observation.state"])


def test_demos_record_environment_state_equal_to_the_state(tmp_path):
    root = tmp_path / "ds"
    assert main(["--task", "LiftTray-v0", "--episodes", "1", "--root", str(root), "--modalities", "--environment-state"]) == 0
    ds = LeRobotDataset("local/LiftTray-v0", root=root)
    assert ds.features["observation.environment_state"]["shape"] == ds.features["observation.state"]["shape"]
    for i in (0, len(ds) - 1):
        assert torch.equal(ds[i]["observation.environment_state"], ds[i]["observation.state"])
