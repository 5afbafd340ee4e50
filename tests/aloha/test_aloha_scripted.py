"""The scripted ALOHA experts succeed as lerobot-eval counts success, acting in gym-aloha's joint-position action
space; their IK frame is the frame gym-aloha's end-effector models weld their mocap bodies to."""

import mujoco
import numpy as np
import pytest
from gym_aloha.constants import START_ARM_POSE

from lerobot_hemidiff.aloha import scripted, tasks


@pytest.mark.parametrize("task", list(tasks.TASKS))
@pytest.mark.parametrize("seed", [0, 7])
def test_the_expert_succeeds_without_rendering(task, seed):
    env = tasks.make_env(task)
    outcome = scripted.rollout(env, scripted.make_expert(task, env, np.random.default_rng(seed)), seed)
    assert outcome.success and outcome.max_reward == 4 and outcome.steps < tasks.EPISODE_LENGTH


def test_actions_are_float32_joint_targets_in_the_actuators_ranges():
    task = "AlohaInsertion-v0"
    env = tasks.make_env(task)
    actions = np.stack([s.action for s in scripted.episode(env, scripted.make_expert(task, env), 1)])
    assert actions.dtype == np.float32 and actions.shape[1] == 14
    model = tasks.physics_of(env).model
    for arm, offset in (("left", 0), ("right", 8)):  # MJCF actuators: 6 arm joints, 2 fingers per arm
        low, high = model.actuator_ctrlrange[offset:offset + 6].T
        joints = actions[:, scripted.ARM_DIMS[arm]]
        assert np.all(joints >= low) and np.all(joints <= high)
        assert np.ptp(joints, axis=0).max() > 0.3  # the arm moves
    grippers = actions[:, list(scripted.GRIPPER_DIMS.values())]
    assert grippers.min() >= 0.0 and grippers.max() <= 1.0 and {0.0, 1.0} <= set(np.round(grippers, 6).ravel())


def weld_violation(task, q14, shift=np.zeros(3)) -> float:
    """Largest weld-constraint violation in gym-aloha's end-effector model with the arms at ``q14`` and each mocap
    body at the IK site pose (moved by ``shift``)."""
    model = mujoco.MjModel.from_xml_path(str(task.end_effector_mjcf))
    data = mujoco.MjData(model)
    data.qpos[:16] = START_ARM_POSE
    for arm, start in (("left", 0), ("right", 8)):
        data.qpos[start:start + 6] = q14[scripted.ARM_DIMS[arm]]
    for arm, pose in scripted.BimanualIK(task).ee_poses(q14).items():
        mocap = model.body(f"mocap_{arm}").mocapid[0]
        data.mocap_pos[mocap] = pose.translation() + shift
        data.mocap_quat[mocap] = pose.rotation().wxyz
    mujoco.mj_forward(model, data)
    return float(np.abs(data.efc_pos[data.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY]).max())


def test_the_ik_site_is_where_gym_aloha_welds_the_mocap_body():
    task = tasks.get_task("AlohaTransferCube-v0")
    q14 = np.array(START_ARM_POSE[:7] + START_ARM_POSE[8:15], float)
    q14[scripted.ARM_DIMS["left"]] += [0.3, 0.2, -0.3, 0.4, 0.5, -0.6]
    q14[scripted.ARM_DIMS["right"]] += [-0.2, 0.1, 0.2, -0.5, 0.3, 0.7]
    assert weld_violation(task, q14) < 1e-6
    assert weld_violation(task, q14, shift=np.array([0.0, 0.0, 0.01])) > 0.009  # the check sees a 1 cm error
