"""The LeRobot env config ``bimanual``: features, the observation key mapping, CLI parsing, lerobot-eval."""

import json
import os
import sys
from dataclasses import dataclass

import bounded
import draccus
import numpy as np
import pytest
from lerobot.configs import FeatureType
from lerobot.envs.configs import EnvConfig
from lerobot.envs.factory import make_env
from lerobot.envs.utils import env_to_policy_features, preprocess_observation

from lerobot_hemidiff.env_config import BimanualEnvConfig

os.environ.setdefault("MUJOCO_GL", "egl")


def test_default_features_follow_the_interface_table():
    cfg = BimanualEnvConfig()
    assert cfg.gym_id == "gym_bimanual/LiftTray-v0" and cfg.package_name == "gym_bimanual"
    features = env_to_policy_features(cfg)
    expected = {
        "action": ((14,), FeatureType.ACTION),
        "observation.state": ((14,), FeatureType.STATE),
        "observation.images.top": ((3, 96, 128), FeatureType.VISUAL),
        "observation.images.left_wrist": ((3, 96, 128), FeatureType.VISUAL),
        "observation.images.right_wrist": ((3, 96, 128), FeatureType.VISUAL),
        "observation.pointcloud": ((512, 6), FeatureType.STATE),
        "observation.tactile": ((16, 16, 4), FeatureType.STATE),
        "observation.semantic": ((512, 6), FeatureType.STATE),
    }
    assert {k: (tuple(f.shape), f.type) for k, f in features.items()} == expected


def test_importing_the_bridge_does_not_import_the_envs():
    # only gym_bimanual.constants (plain Python) comes with the plugin; MuJoCo, the envs and sensors do not
    heavy = "('mujoco', 'gym_bimanual.base_env', 'gym_bimanual.sensors', 'gym_bimanual.robot')"
    code = f"import sys, lerobot_hemidiff; print(sorted(m for m in {heavy} if m in sys.modules))"
    result = bounded.run([sys.executable, "-c", code], check=True, timeout=120)
    assert result.stdout.strip() == "[]"


def test_features_follow_the_selected_modalities():
    cfg = BimanualEnvConfig(modalities=["tactile"], cameras=["top"])
    assert set(env_to_policy_features(cfg)) == {
        "action",
        "observation.state",
        "observation.tactile",
    }
    cfg = BimanualEnvConfig(modalities=["rgb"], cameras=["top"], image_size=(48, 64), num_points=128)
    assert env_to_policy_features(cfg)["observation.images.top"].shape == (3, 48, 64)
    with pytest.raises(ValueError, match="unknown modalities \\['lidar'\\]"):
        BimanualEnvConfig(modalities=["rgb", "lidar"])


def test_cli_parsing_of_choice_type_lists_and_dicts():
    @dataclass
    class Wrapper:
        env: EnvConfig

    cfg = draccus.parse(
        Wrapper,
        args=[
            "--env.type=bimanual",
            "--env.task=Handover-v0",
            "--env.modalities=[rgb,tactile]",
            "--env.cameras=[top]",
            '--env.perturbations={"tactile_failure": {"arm": "left"}}',
            '--env.difficulty={"hold_steps": 3}',
        ],
    ).env
    assert isinstance(cfg, BimanualEnvConfig) and cfg.gym_id == "gym_bimanual/Handover-v0"
    assert cfg.gym_kwargs["perturbations"] == {"tactile_failure": {"arm": "left"}}
    assert cfg.gym_kwargs["difficulty"] == {"hold_steps": 3}
    assert cfg.gym_kwargs["modalities"] == ("rgb", "tactile") and "observation.tactile" in cfg.features_map.values()


def test_workspace_box_from_the_command_line_crops_the_environment_cloud():
    @dataclass
    class Wrapper:
        env: EnvConfig

    box = [[-0.45, -0.35, 0.008], [0.45, 0.35, 0.6]]
    cfg = draccus.parse(
        Wrapper,
        args=["--env.type=bimanual", "--env.modalities=[pointcloud]", "--env.num_points=64",
              "--env.image_size=[48,64]", f"--env.workspace_box={json.dumps(box)}"],
    ).env
    assert cfg.gym_kwargs["workspace_box"] == ((-0.45, -0.35, 0.008), (0.45, 0.35, 0.6))
    assert "workspace_box" not in BimanualEnvConfig().gym_kwargs  # None: the environment's default box
    import gymnasium as gym

    env = gym.make(cfg.gym_id, **cfg.gym_kwargs)
    try:
        obs, _ = env.reset(seed=0)
        assert obs["pointcloud"][:, 2].min() >= 0.008  # the table top (z = 0) is cropped away
    finally:
        env.close()


def test_observations_reach_the_policy_under_exactly_the_declared_keys():
    cfg = BimanualEnvConfig(
        cameras=["top", "left_wrist"],
        image_size=(48, 64),
        num_points=64,
        episode_length=3,
    )
    env = make_env(cfg, n_envs=1)["bimanual"][0]
    try:
        obs, _ = env.reset(seed=[0])
        batch = preprocess_observation(obs)
        declared = {k: f for k, f in env_to_policy_features(cfg).items() if k != "action"}
        assert set(batch) == set(declared)
        for key, feature in declared.items():
            assert tuple(batch[key].shape) == (1, *feature.shape), key
        assert env.call("_max_episode_steps") == (3,)
        _, _, _, truncated, _ = env.step(np.stack([env.envs[0].unwrapped.joint_positions()]))
        assert not truncated[0]  # 1 of 3 steps
    finally:
        env.close()


def write_tiny_diffusion_policy(path):
    """A random-init LeRobot diffusion policy (state + one small camera), saved with its processors."""
    from lerobot.configs import PolicyFeature
    from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig
    from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy
    from lerobot.policies.factory import make_pre_post_processors

    cfg = DiffusionConfig(
        input_features={
            "observation.state": PolicyFeature(FeatureType.STATE, (14,)),
            "observation.images.top": PolicyFeature(FeatureType.VISUAL, (3, 48, 64)),
        },
        output_features={"action": PolicyFeature(FeatureType.ACTION, (14,))},
        horizon=8,
        n_action_steps=4,
        down_dims=(16, 32),
        diffusion_step_embed_dim=16,
        num_inference_steps=2,
        pretrained_backbone_weights=None,
        use_group_norm=True,
        crop_shape=None,
        spatial_softmax_num_keypoints=4,
        device="cpu",
        push_to_hub=False,
    )
    DiffusionPolicy(cfg).save_pretrained(path)
    for pipeline in make_pre_post_processors(cfg, dataset_stats=None):
        pipeline.save_pretrained(path)


TASKS = ["LiftTray-v0", "Handover-v0", "PegInHole-v0", "OccludedRetrieve-v0"]


@pytest.mark.slow
@pytest.mark.timeout(360)  # above its CLI run's own limit
def test_lerobot_eval_runs_an_episode_of_each_task(tmp_path):
    write_tiny_diffusion_policy(tmp_path / "policy")
    runs = [
        [
            "lerobot-eval",
            "--env.type=bimanual",
            f"--env.task={task}",
            "--env.modalities=[rgb]",
            "--env.cameras=[top]",
            "--env.image_size=[48,64]",
            "--env.render_size=[120,160]",
            "--env.episode_length=3",
            f"--policy.path={tmp_path / 'policy'}",
            "--policy.device=cpu",
            "--eval.n_episodes=1",
            "--eval.batch_size=1",
            f"--output_dir={tmp_path / task}",
        ]
        for task in TASKS
    ]
    code = (  # lerobot-eval's own entry point, once per task, in one interpreter (imports are the slow part)
        "import sys, lerobot_hemidiff.env_config\n"
        "from lerobot.scripts.lerobot_eval import main\n"
        f"for argv in {json.dumps(runs)}:\n"
        "    sys.argv = argv\n"
        "    main()\n"
    )
    env = {
        **os.environ,
        "MUJOCO_GL": "egl",
        "HF_HUB_OFFLINE": "1",
        "OMP_NUM_THREADS": "1",
    }
    result = bounded.run([sys.executable, "-c", code], env=env, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    assert (result.stderr + result.stdout).count("End of eval") == len(TASKS)
    import av

    for task in TASKS:
        video = tmp_path / task / "videos" / "bimanual_0" / "eval_episode_0.mp4"
        with av.open(str(video)) as container:  # frames at render_size, not the policy camera's 48x64
            stream = container.streams.video[0]
            assert (stream.height, stream.width) == (120, 160), task


@pytest.mark.parametrize(
    "kwargs",
    [
        {"modalities": ["rgb", "pointcloud", "tactile", "semantic"], "cameras": ["top"], "image_size": (32, 40)},
        {"modalities": ["pointcloud", "tactile"], "cameras": ["left_wrist", "right_wrist"], "num_points": 64},
    ],
)
def test_features_are_the_environments_observation_space(kwargs):
    import gymnasium as gym

    cfg = BimanualEnvConfig(**kwargs)
    env = gym.make(cfg.gym_id, **cfg.gym_kwargs)
    try:
        spaces = env.observation_space
        shapes = {
            key: (spaces["pixels"][key.split("/")[1]] if key.startswith("pixels/") else spaces[key]).shape
            for key in cfg.features
            if key != "action"
        }
        assert {k: tuple(f.shape) for k, f in cfg.features.items() if k != "action"} == shapes
        assert set(shapes) == {f"pixels/{c}" for c in spaces.get("pixels", {})} | (set(spaces) - {"pixels"})
        assert cfg.features["action"].shape == env.action_space.shape
    finally:
        env.close()


def test_render_size_from_the_command_line_sizes_render_not_the_observation():
    import gymnasium as gym

    @dataclass
    class Wrapper:
        env: EnvConfig

    cfg = draccus.parse(
        Wrapper, args=["--env.type=bimanual", "--env.modalities=[rgb]", "--env.cameras=[top]", "--env.render_size=[120,160]"]
    ).env
    assert BimanualEnvConfig().gym_kwargs["render_size"] == (480, 640)
    env = gym.make(cfg.gym_id, **cfg.gym_kwargs)
    try:
        obs, _ = env.reset(seed=0)
        assert env.render().shape == (120, 160, 3)
        assert obs["pixels"]["top"].shape == (96, 128, 3) == tuple(cfg.features["pixels/top"].shape)
    finally:
        env.close()
