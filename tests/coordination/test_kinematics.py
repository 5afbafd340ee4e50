"""Forward kinematics: agreement with MuJoCo, the packaged description, checkpoint fingerprints, bad input."""

import gymnasium as gym
import mujoco
import numpy as np
import pytest
import torch
from coordination_helpers import (
    CARTESIAN_LEFT,
    CARTESIAN_MJCF,
    CARTESIAN_RIGHT,
    cartesian_joints,
    pose,
    random_joints,
)
from gym_bimanual import robot  # importing the package registers the tasks

from lerobot_hemidiff.coordination import (
    DEFAULT_LEFT_ARM,
    DEFAULT_RIGHT_ARM,
    DEFAULT_ROBOT_DESCRIPTION,
    ArmChain,
    BimanualKinematics,
    RobotDescriptionMismatchError,
    description_fingerprint,
    kinematic_mjcf,
    load_robot_description,
)


def _rotation_angle_np(R_a: np.ndarray, R_b: np.ndarray) -> float:
    R = R_a.T @ R_b
    sin = np.linalg.norm([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / 2
    return float(np.arctan2(sin, (np.trace(R) - 1) / 2))


def test_fk_matches_env_ee_poses_on_100_random_joint_vectors(robot_kinematics):
    env = gym.make("gym_bimanual/LiftTray-v0", modalities=(), render_mode=None).unwrapped
    low, high = env.action_space.low, env.action_space.high
    q = torch.from_numpy(np.random.default_rng(0).uniform(low, high, (100, 14)).astype(np.float32))
    T_left, T_right = robot_kinematics(q)
    assert T_left.shape == T_right.shape == (100, 4, 4) and T_left.dtype == torch.float32
    worst_translation, worst_rotation = 0.0, 0.0
    for i in range(100):
        for T, T_env in zip((T_left[i], T_right[i]), env.ee_poses(q[i].numpy())):
            T = T.double().numpy()
            worst_translation = max(worst_translation, np.linalg.norm(T[:3, 3] - T_env[:3, 3]))
            worst_rotation = max(worst_rotation, _rotation_angle_np(T[:3, :3], T_env[:3, :3]))
    assert worst_translation < 1e-4 and worst_rotation < 1e-3, (worst_translation, worst_rotation)


def test_fk_is_batched_over_batch_and_horizon(robot_kinematics):
    q = random_joints(8 * 5).reshape(8, 5, 14)
    T_left, T_right = robot_kinematics(q)
    assert T_left.shape == (8, 5, 4, 4)
    flat_left, flat_right = robot_kinematics(q.reshape(-1, 14))
    torch.testing.assert_close(T_left.reshape(-1, 4, 4), flat_left)
    torch.testing.assert_close(T_right.reshape(-1, 4, 4), flat_right)


def test_grippers_do_not_enter_fk(robot_kinematics):
    q = random_joints(4)
    moved = q.clone()
    moved[:, [6, 13]] = 1.0 - moved[:, [6, 13]]
    for a, b in zip(robot_kinematics(q), robot_kinematics(moved)):
        torch.testing.assert_close(a, b)


def test_relative_pose_is_left_inverse_times_right(robot_kinematics):
    q = random_joints(16, seed=1)
    T_left, T_right = robot_kinematics(q)
    expected = torch.linalg.inv(T_left.double()) @ T_right.double()
    torch.testing.assert_close(robot_kinematics.relative_pose(q).double(), expected, atol=1e-5, rtol=0)


def test_fk_gradient_matches_finite_differences(robot_kinematics):
    q = random_joints(3, seed=2).double()
    q.requires_grad_(True)
    weights = torch.randn(3, 4, 4, generator=torch.Generator().manual_seed(0)).double()

    def objective(joints):
        return (robot_kinematics.relative_pose(joints).double() * weights).sum()

    (grad,) = torch.autograd.grad(objective(q), q)
    h = 1e-3
    numeric = torch.zeros_like(q)
    with torch.no_grad():
        for i in range(3):
            for j in range(14):
                step = torch.zeros_like(q)
                step[i, j] = h
                numeric[i, j] = (objective(q + step) - objective(q - step)) / (2 * h)
    torch.testing.assert_close(grad, numeric, atol=2e-3, rtol=2e-3)
    assert grad[:, [6, 13]].abs().max() == 0


def test_cartesian_robot_fk_composes_base_poses(cartesian_kinematics):
    left_local = pose(torch.eye(3), torch.tensor([0.1, 0.2, 0.3]))
    yaw = torch.tensor([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    right_local = pose(yaw, torch.tensor([0.0, 0.0, 0.4]))
    T_left, T_right = cartesian_kinematics(cartesian_joints(left_local, right_local))
    torch.testing.assert_close(T_left, pose(torch.eye(3), torch.tensor([-0.4, 0.2, 0.3])), atol=1e-6, rtol=0)
    # Right base: (0.5, 0.1, 0) yawed +90 degrees, then the local yaw of +90 degrees: 180 degrees in total.
    torch.testing.assert_close(T_right, pose(yaw @ yaw, torch.tensor([0.5, 0.1, 0.4])), atol=1e-6, rtol=0)


KINEMATIC_ARRAYS = ("body_parentid", "body_pos", "body_quat", "jnt_type", "jnt_bodyid", "jnt_pos", "jnt_axis",
                    "jnt_range", "site_bodyid", "site_pos", "site_quat")
"""The compiled model's arrays that define the kinematic tree (MuJoCo versions write the same tree as other text)."""


def same_kinematics(text_a: str, text_b: str) -> bool:
    """Whether two MJCF texts compile to the same bodies, joints and sites."""
    a, b = (mujoco.MjModel.from_xml_string(text) for text in (text_a, text_b))
    if [a.body(i).name for i in range(a.nbody)] != [b.body(i).name for i in range(b.nbody)]:
        return False
    return all(getattr(a, key).shape == getattr(b, key).shape and np.allclose(getattr(a, key), getattr(b, key), atol=1e-9)
               for key in KINEMATIC_ARRAYS)


def test_packaged_description_is_the_envs_robot_mjcf():
    packaged = DEFAULT_ROBOT_DESCRIPTION.read_text()
    assert same_kinematics(packaged, kinematic_mjcf(robot.robot_mjcf())), (
        "coordination/assets/bimanual_robot.xml is out of date; regenerate it with the oldest supported MuJoCo (its "
        "text must compile on every MuJoCo in pyproject.toml's range):\n"
        "python -c \"import gym_bimanual.robot as r; from lerobot_hemidiff.coordination import kinematic_mjcf, "
        "DEFAULT_ROBOT_DESCRIPTION as p; p.write_text(kinematic_mjcf(r.robot_mjcf()))\""
    )
    assert load_robot_description(None) == packaged
    # Reading the packaged file by path gives the same text (kinematic_mjcf is idempotent), so it fingerprints the same.
    assert load_robot_description(DEFAULT_ROBOT_DESCRIPTION) == packaged


def test_mjcf_with_meshes_reduces_to_a_self_contained_kinematic_description(tmp_path):
    aloha = robot.ASSETS_DIR + "/robots/aloha/robot.xml"
    text = load_robot_description(aloha)
    assert "file=" not in text and "<mesh " not in text
    (tmp_path / "copy.xml").write_text(text)  # compiles away from the meshes' folder
    kinematics = BimanualKinematics(
        load_robot_description(tmp_path / "copy.xml"),
        ArmChain("left_arm_mount", "left/gripper", DEFAULT_LEFT_ARM.joint_dims),
        ArmChain("right_arm_mount", "right/gripper", DEFAULT_RIGHT_ARM.joint_dims),
    )
    model = mujoco.MjModel.from_xml_path(aloha)
    data = mujoco.MjData(model)
    q = random_joints(1, seed=3)[0]
    for arm, dims in (("left", DEFAULT_LEFT_ARM.joint_dims), ("right", DEFAULT_RIGHT_ARM.joint_dims)):
        for name, value in zip(robot.ARM_JOINT_NAMES, q[list(dims)]):
            data.qpos[model.joint(f"{arm}/{name}").qposadr[0]] = float(value)
    mujoco.mj_kinematics(model, data)
    T_left, T_right = kinematics(q)
    for T, site in ((T_left, "left/gripper"), (T_right, "right/gripper")):
        np.testing.assert_allclose(T[:3, 3].numpy(), data.site(site).xpos, atol=1e-5)


def test_state_dict_round_trip_and_description_mismatch(robot_kinematics, cartesian_kinematics):
    state = robot_kinematics.state_dict()
    assert set(state) == {"robot_description", "robot_description_sha256"}
    clone = BimanualKinematics(load_robot_description(None), DEFAULT_LEFT_ARM, DEFAULT_RIGHT_ARM)
    clone.load_state_dict(state)
    assert clone.description == robot_kinematics.description == load_robot_description(None)
    assert robot_kinematics.description_fingerprint == description_fingerprint(load_robot_description(None))
    with pytest.raises(RobotDescriptionMismatchError, match="robot description sha256") as err:
        cartesian_kinematics.load_state_dict(state, strict=False)
    assert robot_kinematics.description_fingerprint in str(err.value)
    assert cartesian_kinematics.description_fingerprint in str(err.value)


def test_urdf_description(tmp_path):
    arm = """
      <link name="{p}_base"/><link name="{p}_l1"/><link name="{p}_tcp"/>
      <joint name="{p}_mount" type="fixed"><parent link="world"/><child link="{p}_base"/><origin xyz="{x} 0 0"/></joint>
      <joint name="{p}_j0" type="revolute"><parent link="{p}_base"/><child link="{p}_l1"/><axis xyz="0 0 1"/>
        <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>"""
    joints = "".join(
        f"""<joint name="{p}_j{i}" type="revolute"><parent link="{p}_l{i}"/><child link="{p}_l{i + 1}"/>
        <origin xyz="0.3 0 0"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>"""
        for p in ("l", "r") for i in range(1, 6)
    )
    links = "".join(f'<link name="{p}_l{i}"/>' for p in ("l", "r") for i in range(2, 7))
    tcps = "".join(
        f"""<joint name="{p}_tool" type="fixed"><parent link="{p}_l6"/><child link="{p}_tcp"/><origin xyz="0.1 0 0"/></joint>"""
        for p in ("l", "r")
    )
    urdf = f'<robot name="planar_pair"><link name="world"/>{arm.format(p="l", x=-1)}{arm.format(p="r", x=1)}{links}{joints}{tcps}</robot>'
    path = tmp_path / "pair.urdf"
    path.write_text(urdf)
    kinematics = BimanualKinematics(
        load_robot_description(path), ArmChain("l_base", "l_tcp", (0, 1, 2, 3, 4, 5)), ArmChain("r_base", "r_tcp", (7, 8, 9, 10, 11, 12))
    )
    q = torch.zeros(14)
    q[0], q[7] = 0.5, -0.5  # planar arms: straight links, the whole arm yawed by the first joint
    T_left, T_right = kinematics(q)
    reach = 5 * 0.3 + 0.1
    torch.testing.assert_close(T_left[:3, 3], torch.tensor([-1 + reach * np.cos(0.5), reach * np.sin(0.5), 0.0], dtype=torch.float32), atol=1e-5, rtol=0)
    torch.testing.assert_close(T_right[:3, 3], torch.tensor([1 + reach * np.cos(-0.5), reach * np.sin(-0.5), 0.0], dtype=torch.float32), atol=1e-5, rtol=0)


@pytest.mark.parametrize(
    ("left", "message"),
    [
        (ArmChain("left/nope", "left/tcp", DEFAULT_LEFT_ARM.joint_dims), "arm root 'left/nope' is not a body"),
        (ArmChain("left/arm_mount", "left/nope", DEFAULT_LEFT_ARM.joint_dims), "arm TCP 'left/nope' is neither a body nor a site"),
        (ArmChain("left/arm_mount", "left/tcp", (0, 1, 2, 3, 4)), "joint_dims .* has 5 entries but the chain"),
        (ArmChain("left/shoulder_link", "left/tcp", DEFAULT_LEFT_ARM.joint_dims), "arm root 'left/shoulder_link' moves"),
    ],
)
def test_bad_arm_chains_are_named(left, message):
    with pytest.raises(ValueError, match=message):
        BimanualKinematics(load_robot_description(None), left, DEFAULT_RIGHT_ARM)


def test_bad_descriptions_are_named(tmp_path):
    with pytest.raises(FileNotFoundError, match="is not a file"):
        load_robot_description(tmp_path / "missing.xml")
    with pytest.raises(ValueError, match="not valid XML"):
        BimanualKinematics("<mujoco>", CARTESIAN_LEFT, CARTESIAN_RIGHT)
    with pytest.raises(ValueError, match="root element <sdf>"):
        BimanualKinematics("<sdf/>", CARTESIAN_LEFT, CARTESIAN_RIGHT)
    offset_joint = CARTESIAN_MJCF.replace('name="left/rz"', 'name="left/rz" pos="0 0 0.1"')
    with pytest.raises(ValueError, match="joint 'left/rz' has a non-zero pos"):
        BimanualKinematics(offset_joint, CARTESIAN_LEFT, CARTESIAN_RIGHT)


def test_too_few_action_dims_is_named(robot_kinematics):
    with pytest.raises(ValueError, match="joint actions have 12 dims"):
        robot_kinematics(torch.zeros(2, 12))
