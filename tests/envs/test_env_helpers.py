"""The base env's task helpers and the gymnasium-robotics utilities they stand on: same values as the MuJoCo
arithmetic they replace."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import sys

import bounded
import gym_bimanual
import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gym_bimanual import geometry, robot
from gym_bimanual.base_env import (
    FALL_HEIGHT,
    TARGET_BODY,
    TARGET_HALF_THICKNESS,
    BimanualEnv,
)


def test_rotations_match_mujoco():
    rng = np.random.default_rng(0)
    for yaw in np.concatenate([rng.uniform(-np.pi, np.pi, 50), [0.0, np.pi / 2, np.pi]]):
        np.testing.assert_array_equal(geometry.quat_from_yaw(yaw), [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
        assert geometry.yaw_of(geometry.quat_from_yaw(yaw)) == pytest.approx(np.arctan2(np.sin(yaw), np.cos(yaw)))
    for _ in range(100):
        quat = rng.normal(size=4)
        quat /= np.linalg.norm(quat)
        expected = np.empty(9)
        mujoco.mju_quat2Mat(expected, quat)
        np.testing.assert_allclose(geometry.quat_to_mat(quat), expected.reshape(3, 3), rtol=0, atol=1e-15)
        assert geometry.tilt_deg(quat) == pytest.approx(np.degrees(np.arccos(np.clip(expected[8], -1, 1))), abs=1e-9)


def test_importing_the_suite_prints_nothing():
    code = "import gym_bimanual.base_env, gymnasium_robotics"
    result = bounded.run([sys.executable, "-c", code], check=True, timeout=120)
    assert result.stderr == "" and result.stdout == ""


@pytest.fixture(scope="module")
def env():
    env = gym.make("gym_bimanual/Handover-v0", modalities=())
    env.reset(seed=0)
    yield env.unwrapped
    env.close()


def test_name_lookups_and_tcp_poses_match_mujocos_accessors(env):
    model, data = env.model, env.data
    for arm in robot.ARMS:
        assert env._arm_qpos[arm] == [model.joint(j).qposadr[0] for j in robot.ARM_JOINTS[arm]]
        assert env._finger_ctrl[arm] == [model.actuator(j).id for j in robot.FINGER_JOINTS[arm]]
        site = model.site(robot.TCP_SITES[arm]).id
        T = env.tcp_pose(arm)
        np.testing.assert_array_equal(T[:3, :3], data.site_xmat[site].reshape(3, 3))
        np.testing.assert_array_equal(T[:3, 3], data.site_xpos[site])
        np.testing.assert_array_equal(T[3], [0, 0, 0, 1])
    np.testing.assert_array_equal(env.ee_poses(env.joint_positions())[1], env.tcp_pose("right"))
    assert env._body_geoms("bar") == {model.geom("bar/geom").id}


def test_free_body_and_target_placement_write_the_pose(env):
    env._place_free_body("bar", (0.1, -0.05), 0.3, 0.7)
    adr = env.model.joint("bar/free").qposadr[0]
    np.testing.assert_array_equal(env.data.qpos[adr : adr + 7], [0.1, -0.05, 0.3, np.cos(0.35), 0, 0, np.sin(0.35)])
    env._place_target((0.2, 0.1))
    mujoco.mj_forward(env.model, env.data)
    np.testing.assert_array_equal(env.target_pos(), [0.2, 0.1, TARGET_HALF_THICKNESS])
    assert env.model.body(TARGET_BODY).mocapid[0] >= 0
    assert not env._fell("bar")
    env._place_free_body("bar", (0.1, -0.05), FALL_HEIGHT - 0.01, 0.0)
    mujoco.mj_forward(env.model, env.data)
    assert env._fell("bar") and env._fell("target", "bar") and not env._fell("target")


def test_planar_pose_sampling_is_uniform_in_its_ranges_and_seeded():
    draw = [BimanualEnv._sample_planar_pose(np.random.default_rng(s), (0.1, -0.2), (0.03, 0.04), 5.0) for s in range(200)]
    xy = np.array([d[0] for d in draw])
    yaw = np.array([d[1] for d in draw])
    assert np.all(np.abs(xy - [0.1, -0.2]) <= [0.03, 0.04]) and np.all(np.abs(yaw) <= np.deg2rad(5.0))
    assert xy[:, 0].std() > 0.01 and yaw.std() > 0.02
    again = BimanualEnv._sample_planar_pose(np.random.default_rng(7), (0.1, -0.2), (0.03, 0.04), 5.0)
    np.testing.assert_array_equal(again[0], draw[7][0])


def test_stage_ladder_takes_the_first_rung_that_holds():
    assert BimanualEnv.stage_ladder((False, 3, 0.0), (True, 2, 0.25), (True, 1, 0.5), (True, 0, 0.9)) == (2, 0.25)
    assert BimanualEnv.stage_ladder((False, 1, 0.0), (True, 0, np.float64(0.5))) == (0, 0.5)
    with pytest.raises(ValueError, match="last rung"):
        BimanualEnv.stage_ladder((False, 1, 0.0), (False, 0, 0.0))


def test_reach_progress_is_exp_of_the_mean_tcp_distance(env):
    point = env.tcp_pose("left")[:3, 3] + [0.1, 0.0, 0.0]
    assert env._reach_progress(("left", point)) == pytest.approx(np.exp(-0.5))
    far = env.tcp_pose("right")[:3, 3] + [0.0, 0.3, 0.0]
    assert env._reach_progress(("left", point), ("right", far)) == pytest.approx(np.exp(-5.0 * 0.2))


@pytest.mark.parametrize("task", list(gym_bimanual.TASKS))
def test_graspable_boxes_share_the_object_friction_and_are_named_after_their_body(task):
    from gym_bimanual.base_env import OBJECT_FRICTION

    env = gym.make(f"gym_bimanual/{task}-v0", modalities=())
    model = env.unwrapped.model
    body = model.body(env.unwrapped.main_body)
    geoms = [model.geom(g) for g in range(model.ngeom) if model.geom_bodyid[g] == body.id]
    assert geoms and all(g.name.startswith(f"{body.name}/") for g in geoms)
    boxes = [g for g in geoms if g.condim[0] == 4]
    assert boxes and all(np.allclose(g.friction, OBJECT_FRICTION) for g in boxes)
    assert all(g.type[0] == mujoco.mjtGeom.mjGEOM_BOX for g in boxes)
    env.close()
