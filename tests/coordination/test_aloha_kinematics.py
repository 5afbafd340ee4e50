"""Forward kinematics of gym-aloha's vx300s arms: the packaged description, agreement with gym-aloha's MuJoCo
model and its rendering env, and the packaged-robot table (chains, names, errors)."""

import gymnasium as gym
import mujoco
import numpy as np
import pytest
import torch
from gym_bimanual.constants import ARM_CHAINS, ARMS

from lerobot_hemidiff.coordination import (
    DEFAULT_LEFT_ARM,
    DEFAULT_RIGHT_ARM,
    ROBOTS,
    ArmChain,
    BimanualKinematics,
    RobotDescriptionMismatchError,
    kinematic_mjcf,
    load_robot_description,
    robot_chains,
    rotation_angle,
)

ALOHA_TASK_XMLS = ("bimanual_viperx_transfer_cube.xml", "bimanual_viperx_insertion.xml")
"""gym-aloha's task scenes; both hold the same two vx300s arms."""
TCP_SITES = {"left": "cali_left_site1", "right": "cali_right_site1"}
"""The oracle's TCPs: gym-aloha's calibration sites, 0.15 m ahead of each ``vx300s_<arm>/gripper_link``."""
ARM_JOINT_DIMS = {"left": DEFAULT_LEFT_ARM.joint_dims, "right": DEFAULT_RIGHT_ARM.joint_dims}
"""The joint dims the policy uses by default (gym_bimanual's ALOHA layout: left 0-5, right 7-12)."""


@pytest.fixture(scope="module")
def aloha_constants():
    return pytest.importorskip("gym_aloha.constants", reason="gym-aloha is not installed (lerobot[aloha])")


@pytest.fixture(scope="module")
def aloha_kinematics() -> BimanualKinematics:
    """Built as the policy builds it: ``ArmChain(*arm_chain, joint_dims)`` per arm."""
    chains = robot_chains("gym_aloha")
    left, right = (ArmChain(*chains[arm], ARM_JOINT_DIMS[arm]) for arm in ARMS)
    return BimanualKinematics(load_robot_description("gym_aloha"), left, right)


def _world_pose(position: np.ndarray, xmat: np.ndarray) -> torch.Tensor:
    T = torch.eye(4, dtype=torch.float64)
    T[:3, :3], T[:3, 3] = torch.from_numpy(xmat.reshape(3, 3)), torch.from_numpy(position)
    return T


def _assert_poses_match(T_fk: torch.Tensor, T_sim: torch.Tensor, atol: float = 1e-5) -> None:
    """World (or relative) poses ``(..., 4, 4)`` agree within ``atol`` metres and ``atol`` radians."""
    T_fk = T_fk.double()
    translation = (T_fk[..., :3, 3] - T_sim[..., :3, 3]).norm(dim=-1).max().item()
    rotation = rotation_angle(T_fk[..., :3, :3].transpose(-1, -2) @ T_sim[..., :3, :3]).max().item()
    assert translation < atol and rotation < atol, (translation, rotation)


def test_packaged_gym_aloha_description_is_gym_alohas_mjcf(aloha_constants):
    packaged = ROBOTS["gym_aloha"].description.read_text()
    assert packaged == kinematic_mjcf(aloha_constants.ASSETS_DIR / ALOHA_TASK_XMLS[0]), (
        "coordination/assets/gym_aloha_robot.xml is out of date; regenerate it with\n"
        "python -c \"import gym_aloha.constants as c; from lerobot_hemidiff.coordination import kinematic_mjcf, "
        f"ROBOTS; ROBOTS['gym_aloha'].description.write_text(kinematic_mjcf(c.ASSETS_DIR / '{ALOHA_TASK_XMLS[0]}'))\""
    )
    assert load_robot_description("gym_aloha") == packaged
    assert load_robot_description(ROBOTS["gym_aloha"].description) == packaged


@pytest.mark.parametrize("task_xml", ALOHA_TASK_XMLS)
def test_fk_matches_gym_alohas_model_within_joint_limits(aloha_kinematics, aloha_constants, task_xml):
    model = mujoco.MjModel.from_xml_path(str(aloha_constants.ASSETS_DIR / task_xml))
    data = mujoco.MjData(model)
    # gym-aloha's own layout: dim i of the action / agent_pos is JOINTS[i] = "<arm>_arm_<joint>" (or a gripper).
    arm_joints = {
        dim: model.joint("vx300s_{}/{}".format(*label.split("_arm_")))
        for dim, label in enumerate(aloha_constants.JOINTS)
        if not label.endswith("gripper")
    }
    rng = np.random.default_rng(0)
    samples = 32
    q = np.zeros((samples, len(aloha_constants.JOINTS)))
    q[:, [6, 13]] = rng.uniform(0, 1, (samples, 2))  # grippers: outside FK
    T_sim = {arm: torch.zeros(samples, 4, 4, dtype=torch.float64) for arm in ARMS}
    for i in range(samples):
        for dim, joint in arm_joints.items():
            q[i, dim] = data.qpos[joint.qposadr[0]] = rng.uniform(*joint.range)
        mujoco.mj_kinematics(model, data)
        for arm in ARMS:
            T_sim[arm][i] = _world_pose(data.site(TCP_SITES[arm]).xpos, data.site(TCP_SITES[arm]).xmat)
    joints = torch.from_numpy(q).float()
    T_left, T_right = aloha_kinematics(joints)
    _assert_poses_match(T_left, T_sim["left"])
    _assert_poses_match(T_right, T_sim["right"])
    _assert_poses_match(aloha_kinematics.relative_pose(joints), torch.linalg.inv(T_sim["left"]) @ T_sim["right"])


def test_fk_of_agent_pos_matches_the_rendering_env(aloha_kinematics, aloha_constants):
    env = gym.make("gym_aloha/AlohaTransferCube-v0", obs_type="pixels_agent_pos")
    try:
        observation, _ = env.reset(seed=0)
        physics = env.unwrapped._env.physics
        action = observation["agent_pos"].copy()
        action[[0, 1, 3, 5, 7, 8, 10, 11]] += [0.3, 0.2, 0.5, -0.4, -0.3, 0.1, 0.6, 0.4]  # away from the reset pose
        for _ in range(3):
            observation, *_ = env.step(action.astype(np.float32))
            T_left, T_right = aloha_kinematics(torch.from_numpy(observation["agent_pos"]))
            for T, site in ((T_left, TCP_SITES["left"]), (T_right, TCP_SITES["right"])):
                T_sim = _world_pose(physics.named.data.site_xpos[site], physics.named.data.site_xmat[site])
                _assert_poses_match(T, T_sim)
    finally:
        env.close()


def test_each_packaged_robot_builds_from_its_own_chains():
    assert robot_chains(None) == robot_chains("gym_bimanual") == ARM_CHAINS
    assert robot_chains("gym_aloha") == {arm: (f"vx300s_{arm}", TCP_SITES[arm]) for arm in ARMS}
    for name in ROBOTS:
        chains = robot_chains(name)
        BimanualKinematics(load_robot_description(name), *(ArmChain(*chains[arm], ARM_JOINT_DIMS[arm]) for arm in ARMS))


def test_unknown_robots_are_named(tmp_path):
    with pytest.raises(FileNotFoundError, match="'gym_alhoa' is not a file .* nor a packaged robot .*'gym_aloha'"):
        load_robot_description("gym_alhoa")
    with pytest.raises(ValueError, match="not a packaged robot .*'gym_bimanual', 'gym_aloha'.*--policy.left_arm_chain"):
        robot_chains(str(tmp_path / "my_robot.xml"))


def test_checkpoint_of_the_other_packaged_robot_names_it(robot_kinematics, aloha_kinematics):
    with pytest.raises(RobotDescriptionMismatchError) as err:
        aloha_kinematics.load_state_dict(robot_kinematics.state_dict())
    message = str(err.value)
    assert "the packaged robot 'gym_bimanual') but" in message and "the packaged robot 'gym_aloha'):" in message
    assert message.endswith("--policy.robot_description=gym_bimanual")
