"""The composed robot scene: names, cameras, gripper mapping, kinematics-only MJCF, ee_poses."""

import mujoco
import numpy as np
import pytest
from gym_bimanual import robot
from gym_bimanual.tasks.lift_tray import LiftTrayEnv


@pytest.fixture(scope="module")
def env():
    env = LiftTrayEnv(modalities=())
    env.reset(seed=0)
    yield env
    env.close()


def random_q(rng, env):
    low, high = env.action_space.low.astype(float), env.action_space.high.astype(float)
    home = robot.HOME_QPOS
    return np.clip(home + rng.uniform(-0.5, 0.5, robot.ACTION_DIM), low, high)


def test_scene_has_named_cameras_sites_fingers_and_floor():
    model = robot.build_scene().compile()
    names = lambda n, kind: {mujoco.mj_id2name(model, kind, i) for i in range(n)}
    assert {"top", "left_wrist", "right_wrist"} <= names(model.ncam, mujoco.mjtObj.mjOBJ_CAMERA)
    assert set(robot.TCP_SITES.values()) <= names(model.nsite, mujoco.mjtObj.mjOBJ_SITE)
    assert set(robot.FINGER_BODIES) <= names(model.nbody, mujoco.mjtObj.mjOBJ_BODY)
    assert set(robot.FINGER_COLLISION_GEOMS) <= names(model.ngeom, mujoco.mjtObj.mjOBJ_GEOM)
    for geom, body in zip(robot.FINGER_COLLISION_GEOMS, robot.FINGER_BODIES):
        assert model.body(model.geom(geom).bodyid[0]).name == body
        assert model.geom(geom).contype[0] != 0  # a real collision geom
    assert model.geom("floor").pos[2] == pytest.approx(robot.FLOOR_Z)
    assert model.nu == 16  # 6 arm joints + 2 fingers per arm, all position actuators
    assert np.all(model.actuator_biastype == mujoco.mjtBias.mjBIAS_AFFINE)


def test_tcp_site_sits_ahead_of_gripper_link_between_the_fingers(env):
    for arm in robot.ARMS:
        gripper = env.data.body(robot.GRIPPER_LINKS[arm])
        tcp = env.tcp_pose(arm)
        offset = gripper.xmat.reshape(3, 3).T @ (tcp[:3, 3] - gripper.xpos)
        np.testing.assert_allclose(offset, [robot.TCP_OFFSET, 0, 0], atol=1e-9)
        fingers = [env.data.body(b).xpos for b in robot.FINGER_BODIES if b.startswith(arm)]
        # the closing axis (TCP y) is the direction between the two fingers
        between = fingers[1] - fingers[0]
        assert abs(between @ tcp[:3, 1]) / np.linalg.norm(between) > 0.99


def test_gripper_mapping_round_trip_and_clipping():
    g = np.linspace(0, 1, 11)
    np.testing.assert_allclose(robot.finger_to_gripper(robot.gripper_to_finger(g)), g, atol=1e-12)
    assert robot.gripper_to_finger(2.0) == pytest.approx(robot.FINGER_CTRL_RANGE[1])
    assert robot.finger_to_gripper(0.0) == 0.0


def test_gripper_one_is_open(env):
    model = env.model
    data = mujoco.MjData(model)
    gaps = []
    for g in (0.0, 1.0):
        for joint in robot.FINGER_JOINTS["left"]:
            data.qpos[model.joint(joint).qposadr[0]] = robot.gripper_to_finger(g)
        mujoco.mj_kinematics(model, data)
        a, b = (data.body(f).xpos for f in robot.FINGER_BODIES[:2])
        gaps.append(np.linalg.norm(a - b))
    assert gaps[1] > gaps[0] + 0.05


def test_robot_mjcf_matches_scene_kinematics(env):
    xml = env.robot_mjcf()
    model = mujoco.MjModel.from_xml_string(xml)
    assert model.njnt == 12 and model.ngeom == 0 and model.nmesh == 0
    data = mujoco.MjData(model)
    rng = np.random.default_rng(1)
    for _ in range(5):
        q = random_q(rng, env)
        for arm in robot.ARMS:
            for name, value in zip(robot.ARM_JOINTS[arm], q[robot.ARM_INDICES[arm]]):
                data.qpos[model.joint(name).qposadr[0]] = value
        mujoco.mj_kinematics(model, data)
        for arm, T in zip(robot.ARMS, env.ee_poses(q)):
            np.testing.assert_allclose(data.site(robot.TCP_SITES[arm]).xpos, T[:3, 3], atol=1e-9)
            np.testing.assert_allclose(data.site(robot.TCP_SITES[arm]).xmat.reshape(3, 3), T[:3, :3], atol=1e-9)
            np.testing.assert_allclose(data.body(robot.BASE_BODIES[arm]).xpos, robot.ARM_BASE_POS[arm], atol=1e-9)


def test_ee_poses_agrees_with_sim_after_stepping_and_does_not_disturb_it(env):
    env.reset(seed=3)
    rng = np.random.default_rng(3)
    for _ in range(3):
        env.step(random_q(rng, env))
    qpos_before = env.data.qpos.copy()
    T_left, T_right = env.ee_poses(env.joint_positions())
    np.testing.assert_array_equal(env.data.qpos, qpos_before)
    np.testing.assert_allclose(T_left, env.tcp_pose("left"), atol=1e-9)
    np.testing.assert_allclose(T_right, env.tcp_pose("right"), atol=1e-9)
    assert T_left.shape == (4, 4) and np.allclose(T_left[3], [0, 0, 0, 1])
    with pytest.raises(ValueError, match="shape"):
        env.ee_poses(np.zeros(12))


def test_arms_track_a_held_target_closely(env):
    """Gravity compensation and stiff actuators: a constant target is reached to well under a millimetre."""
    env.reset(seed=0)
    target = robot.HOME_QPOS + np.array([0.2, 0.1, -0.1, 0.1, 0.2, 0.3, 0.0] * 2)
    for _ in range(15):
        env.step(target)
    tcp_target = env.ee_poses(target)
    for arm, T in zip(robot.ARMS, tcp_target):
        assert np.linalg.norm(env.tcp_pose(arm)[:3, 3] - T[:3, 3]) < 5e-4


def test_new_target_is_ramped_linearly_over_the_control_period(env, monkeypatch):
    env.reset(seed=0)
    start = robot.HOME_QPOS.copy()
    target = start + np.array([0.3] * 6 + [-1.0] + [0.0] * 7)
    waist = env.model.actuator(robot.ARM_JOINTS["left"][0]).id
    seen = []
    real_step = mujoco.mj_step

    def recording_step(model, data, *args):
        seen.append(data.ctrl[waist])
        real_step(model, data, *args)

    monkeypatch.setattr(mujoco, "mj_step", recording_step)
    env.step(target)
    n = env.n_substeps
    assert len(seen) == n
    np.testing.assert_allclose(seen, start[0] + 0.3 * np.arange(1, n + 1) / n, atol=1e-12)
