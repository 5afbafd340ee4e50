"""Task behaviour: registration, seeding, action handling, difficulty options, success tests that can fail."""

import gym_bimanual
import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gym_bimanual import robot
from gym_bimanual.base_env import TaskStatus
from gym_bimanual.tasks.handover import HandoverDifficulty
from gym_bimanual.tasks.lift_tray import PLATE_HALF
from gym_bimanual.tasks.peg_in_hole import PEG_HALF, SOCKET_HALF_LENGTH

TASKS = list(gym_bimanual.TASKS)


@pytest.fixture(scope="module", params=TASKS)
def env(request):
    env = gym.make(f"gym_bimanual/{request.param}-v0", modalities=())
    yield env
    env.close()


def object_qpos(env):
    u = env.unwrapped
    arm_dofs = {
        u.model.joint(j).qposadr[0] for a in robot.ARMS for j in (*robot.ARM_JOINTS[a], *robot.FINGER_JOINTS[a])
    }
    return np.array([u.data.qpos[i] for i in range(u.model.nq) if i not in arm_dofs])


def test_registered_with_time_limit_and_description(env):
    assert env.spec.max_episode_steps == gym_bimanual.TASKS[env.spec.id.split("/")[1][:-3]][1]
    assert len(env.unwrapped.task_description) > 10
    assert env.action_space.shape == (14,) and env.action_space.dtype == np.float32
    np.testing.assert_array_equal(env.action_space.low[[6, 13]], 0.0)
    np.testing.assert_array_equal(env.action_space.high[[6, 13]], 1.0)


def test_reset_is_deterministic_under_a_seed_and_randomised_across_seeds(env):
    obs_a, _ = env.reset(seed=7)
    state_a = object_qpos(env)
    obs_b, _ = env.reset(seed=7)
    np.testing.assert_array_equal(object_qpos(env), state_a)
    np.testing.assert_array_equal(obs_a["agent_pos"], obs_b["agent_pos"])
    env.reset(seed=8)
    assert np.abs(object_qpos(env) - state_a).max() > 1e-3


def test_nan_action_raises_naming_indices(env):
    env.reset(seed=0)
    action = robot.HOME_QPOS.astype(np.float32)
    action[[2, 9]] = [np.nan, np.inf]
    with pytest.raises(ValueError, match=r"non-finite.*\[2, 9\]"):
        env.step(action)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(13, dtype=np.float32))


def test_out_of_range_actions_are_clipped_to_joint_limits(env):
    obs, _ = env.reset(seed=0)
    action = np.full(14, 50.0, dtype=np.float32)
    action[:3] = -50.0
    obs, *_ = env.step(action)
    u = env.unwrapped
    np.testing.assert_allclose(u._target, np.clip(action, env.action_space.low, env.action_space.high), atol=1e-6)
    for arm in robot.ARMS:
        ctrl = u.data.ctrl[[u.model.actuator(j).id for j in robot.ARM_JOINTS[arm]]]
        ranges = np.array([u.model.joint(j).range for j in robot.ARM_JOINTS[arm]])
        assert np.all(ctrl >= ranges[:, 0] - 1e-9) and np.all(ctrl <= ranges[:, 1] + 1e-9)
    assert env.observation_space["agent_pos"].contains(obs["agent_pos"])


def test_doing_nothing_neither_succeeds_nor_fails(env):
    env.reset(seed=1)
    for _ in range(5):
        _, reward, terminated, _, info = env.step(robot.HOME_QPOS.astype(np.float32))
    assert not terminated and not info["is_success"] and info["stage"] == 0
    assert 0.0 <= reward < 1.0 / (env.unwrapped.num_stages + 1)


def test_object_off_the_table_ends_the_episode_as_failure(env):
    u = env.unwrapped
    env.reset(seed=0)
    adr = u.model.joint(f"{u.main_body}/free").qposadr[0]
    u.data.qpos[adr : adr + 3] = [0.0, 0.0, -0.5]
    _, _, terminated, _, info = env.step(robot.HOME_QPOS.astype(np.float32))
    assert terminated and info["failed"] and not info["is_success"]


def test_difficulty_presets_dict_overrides_and_errors():
    hard = gym.make("gym_bimanual/Handover-v0", modalities=(), difficulty="hard").unwrapped
    assert hard.difficulty.place_on_target and hard.num_stages == 4
    custom = gym.make("gym_bimanual/Handover-v0", modalities=(), difficulty={"target_tolerance": 0.01}).unwrapped
    assert custom.difficulty == HandoverDifficulty(target_tolerance=0.01) and custom.num_stages == 3
    with pytest.raises(ValueError, match=r"unknown difficulty fields \['tolerance'\]"):
        gym.make("gym_bimanual/Handover-v0", modalities=(), difficulty={"tolerance": 0.01})
    with pytest.raises(ValueError, match="unknown difficulty 'extreme'"):
        gym.make("gym_bimanual/LiftTray-v0", modalities=(), difficulty="extreme")
    with pytest.raises(ValueError, match="control_hz"):
        gym.make("gym_bimanual/LiftTray-v0", modalities=(), control_hz=0)


def test_control_rate_sets_physics_substeps():
    env = gym.make("gym_bimanual/LiftTray-v0", modalities=(), control_hz=20).unwrapped
    assert env.n_substeps == round(1 / (20 * env.model.opt.timestep))


def test_lift_tray_needs_both_grasps_and_level():
    env = gym.make("gym_bimanual/LiftTray-v0", modalities=()).unwrapped
    env.reset(seed=0)
    adr = env.model.joint("tray/free").qposadr[0]
    env.data.qpos[adr : adr + 3] = [0.0, 0.0, PLATE_HALF[2] + 0.2]  # floating high, not held
    mujoco.mj_forward(env.model, env.data)
    status = env._evaluate()
    assert not status.success and status.stage == 0
    assert env.privileged_state()["tray_pose"][2] == pytest.approx(PLATE_HALF[2] + 0.2)


def test_peg_touching_the_socket_is_not_inserted():
    env = gym.make("gym_bimanual/PegInHole-v0", modalities=()).unwrapped
    env.reset(seed=0)
    socket = env.data.body("socket").xpos.copy()
    adr = env.model.joint("peg/free").qposadr[0]
    # tip resting against the socket's end face, just outside the opening, offset sideways
    tip = socket + [SOCKET_HALF_LENGTH + 0.001, env.hole_half + 0.004, 0.0]
    env.data.qpos[adr : adr + 7] = [tip[0] + PEG_HALF[0], tip[1], socket[2], 1, 0, 0, 0]
    mujoco.mj_forward(env.model, env.data)
    local, _ = env.peg_tip_in_socket()
    assert SOCKET_HALF_LENGTH - local[0] < env.difficulty.insert_depth
    assert not env._evaluate().success
    assert env._evaluate().extra["relative_pose_error"] > 0.0


def test_occluded_cube_hidden_from_top_and_left_wrist_cameras():
    env = gym.make("gym_bimanual/OccludedRetrieve-v0", modalities=()).unwrapped
    cube = env.model.body("cube").id
    renderer = mujoco.Renderer(env.model, 48, 64)
    renderer.enable_segmentation_rendering()
    try:
        for seed in range(3):
            env.reset(seed=seed)
            for camera in ("top", "left_wrist"):
                renderer.update_scene(env.data, camera=camera)
                seg = renderer.render()
                geoms = seg[..., 0][seg[..., 1] == mujoco.mjtObj.mjOBJ_GEOM]
                assert not np.any(env.model.geom_bodyid[geoms] == cube), (seed, camera)
            # lifting the occluder away reveals it to the top camera
            adr = env.model.joint("occluder/free").qposadr[0]
            saved = env.data.qpos[adr : adr + 3].copy()
            env.data.qpos[adr : adr + 3] = [-0.3, 0.25, 0.3]
            mujoco.mj_forward(env.model, env.data)
            renderer.update_scene(env.data, camera="top")
            seg = renderer.render()
            geoms = seg[..., 0][seg[..., 1] == mujoco.mjtObj.mjOBJ_GEOM]
            assert np.any(env.model.geom_bodyid[geoms] == cube)
            env.data.qpos[adr : adr + 3] = saved
    finally:
        renderer.close()


def test_success_needs_hold_steps_consecutive_successful_steps(monkeypatch):
    env = gym.make("gym_bimanual/LiftTray-v0", modalities=(), difficulty={"hold_steps": 3})
    u = env.unwrapped
    env.reset(seed=0)
    pattern = iter([True, True, False, True, True, True])  # the streak breaks once, then holds for 3 steps
    monkeypatch.setattr(u, "_evaluate", lambda: TaskStatus(stage=u.num_stages, success=next(pattern)))
    outcomes = []
    for _ in range(6):
        _, reward, terminated, _, info = env.step(u.joint_positions())
        outcomes.append((info["is_success"], terminated, reward))
    env.close()
    assert outcomes[:5] == [(False, False, pytest.approx(u.num_stages / (u.num_stages + 1)))] * 5
    assert outcomes[5] == (True, True, 1.0)
