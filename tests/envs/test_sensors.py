"""Sensors: point cloud geometry, camera passes, farthest-point sampling, tactile pads, semantic channels."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco
import numpy as np
import pytest
from gym_bimanual import robot
from gym_bimanual.sensors import SensorConfig, SensorSuite
from gym_bimanual.sensors.cameras import CameraRig
from gym_bimanual.sensors.pointcloud import farthest_point_sample
from gym_bimanual.sensors.semantic import class_embedding

BOX = ((-0.45, -0.35, -0.01), (0.45, 0.35, 0.6))
CUBE_TOP = 0.08


def table_scene(with_cube: bool = False) -> mujoco.MjModel:
    """A table (top at z = 0) seen by a camera looking straight down from 1 m, optionally with a cube."""
    spec = mujoco.MjSpec()
    spec.worldbody.add_light(pos=[0, 0, 2], dir=[0, 0, -1])
    spec.worldbody.add_geom(
        name="table",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.6, 0.4, 0.02],
        pos=[0, 0, -0.02],
    )
    spec.worldbody.add_camera(name="top", pos=[0, 0, 1.0], xyaxes=[1, 0, 0, 0, 1, 0], fovy=40)
    if with_cube:
        cube = spec.worldbody.add_body(name="cube", pos=[0.1, 0.05, CUBE_TOP / 2])
        cube.add_freejoint()
        cube.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[CUBE_TOP / 2] * 3, rgba=[1, 0, 0, 1])
    return spec.compile()


def observe(model, modalities=("pointcloud",), excluded=None, **config):
    config = {"cameras": ("top",), "workspace_box": BOX, **config}
    suite = SensorSuite(model, SensorConfig(modalities=modalities, **config))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    try:
        return suite.observe(model, data, excluded_pixels=excluded)
    finally:
        suite.close()


def test_empty_table_cloud_lies_on_the_table_plane_inside_the_box():
    cloud = observe(table_scene())["pointcloud"]
    assert cloud.shape == (512, 6) and cloud.dtype == np.float32
    assert np.abs(cloud[:, 2]).max() < 3e-3
    assert np.all(cloud[:, :3] >= np.array(BOX[0])) and np.all(cloud[:, :3] <= np.array(BOX[1]))
    assert np.all((cloud[:, 3:] >= 0) & (cloud[:, 3:] <= 1))
    # farthest-point sampling spreads the points over the visible table, not one clump
    assert np.ptp(cloud[:, 0]) > 0.5 and np.ptp(cloud[:, 1]) > 0.4


def test_cube_points_are_on_the_cube_and_red():
    cloud = observe(table_scene(with_cube=True))["pointcloud"]
    above = cloud[cloud[:, 2] > 0.005]
    half = CUBE_TOP / 2 + 3e-3
    assert np.all(np.abs(above[:, 0] - 0.1) <= half) and np.all(np.abs(above[:, 1] - 0.05) <= half)
    top = above[np.abs(above[:, 2] - CUBE_TOP) < 3e-3]
    assert len(top) >= 3
    assert np.all(top[:, 3] - top[:, 4] > 0.4) and np.all(top[:, 3] - top[:, 5] > 0.4)  # the top face is red


def test_crop_box_removes_points_outside_it():
    box = ((-0.1, -0.1, -0.01), (0.1, 0.1, 0.6))
    cloud = observe(table_scene(), workspace_box=box, num_points=64)["pointcloud"]
    assert np.all(np.abs(cloud[:, :2]) <= 0.1 + 1e-6)


def test_excluded_pixels_leave_the_cloud():
    model = table_scene()
    mask = np.zeros((96, 128), bool)
    mask[:, 64:] = True  # right image half = world +x for this camera
    cloud = observe(model, excluded={"top": mask})["pointcloud"]
    assert cloud[:, 0].max() < 0.01
    everything = observe(model, excluded={"top": np.ones((96, 128), bool)})["pointcloud"]
    assert not everything.any()


def test_excluded_pixels_for_an_unobserved_camera_is_an_error():
    with pytest.raises(ValueError, match="not observed"):
        observe(table_scene(), excluded={"left_wrist": np.zeros((96, 128), bool)})


def test_rgb_and_depth_in_one_pass_match_mujoco_renderer():
    model = table_scene(with_cube=True)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    rig = CameraRig(model, ("top",), (48, 64), visible_groups=(0, 1, 2), convex_hulls=False)
    frame = rig.render(data, "top", rgb=True, depth=True, segmentation=True)
    rig.close()
    reference = mujoco.Renderer(model, 48, 64)
    reference.update_scene(data, "top")
    reference.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
    rgb = reference.render()
    reference.enable_depth_rendering()
    depth = reference.render()
    reference.close()
    np.testing.assert_array_equal(frame.rgb, rgb)
    np.testing.assert_allclose(frame.depth, depth, rtol=1e-6)
    assert set(np.unique(frame.segmentation)) <= set(range(model.ngeom))
    assert (frame.segmentation == model.geom("table").id).mean() > 0.5


def test_farthest_point_sampling_is_spread_and_deterministic():
    rng = np.random.default_rng(0)
    pts = np.concatenate([rng.normal(0, 0.01, (5000, 3)), [[1.0, 0, 0], [-1.0, 0, 0]]])
    idx = farthest_point_sample(pts, 8)
    assert len(set(idx.tolist())) == 8
    assert {5000, 5001} <= set(idx.tolist())  # the two outliers are the farthest points
    np.testing.assert_array_equal(idx, farthest_point_sample(pts, 8))
    padded = farthest_point_sample(pts[:3], 8)
    assert padded.shape == (8,) and set(padded.tolist()) == {0, 1, 2}
    with pytest.raises(ValueError, match="empty"):
        farthest_point_sample(np.zeros((0, 3)), 4)


def test_semantic_points_share_the_cloud_xyz_and_carry_class_embeddings():
    obs = observe(table_scene(with_cube=True), modalities=("pointcloud", "semantic"))
    np.testing.assert_array_equal(obs["semantic"][:, :3], obs["pointcloud"][:, :3])
    on_table = np.abs(obs["semantic"][:, 2]) < 1e-3
    np.testing.assert_allclose(
        obs["semantic"][on_table, 3:],
        np.tile(class_embedding("world"), (on_table.sum(), 1)),
    )
    on_cube = np.abs(obs["semantic"][:, 2] - CUBE_TOP) < 1e-3
    assert on_table.sum() >= 100 and on_cube.sum() >= 3  # both classes are seen, so the checks below bite
    assert not np.allclose(class_embedding("cube"), class_embedding("world"))
    np.testing.assert_allclose(
        obs["semantic"][on_cube, 3:],
        np.tile(class_embedding("cube"), (on_cube.sum(), 1)),
    )


def test_config_rejects_bad_input():
    with pytest.raises(ValueError, match="unknown modalities"):
        SensorConfig(modalities=("rgb", "sonar"))
    with pytest.raises(ValueError, match="min < max"):
        SensorConfig(workspace_box=((0, 0, 0), (0, 1, 1)))
    with pytest.raises(ValueError, match="unknown camera 'nope'"):
        SensorSuite(table_scene(), SensorConfig(cameras=("nope",), modalities=("rgb",)))


def test_tactile_pads_reject_bad_finger_geoms():
    from gym_bimanual.sensors.tactile import attach_tactile_pads

    spec = mujoco.MjSpec()
    for name in ("a", "b"):
        body = spec.worldbody.add_body(name=name, pos=[0.05 if name == "a" else -0.05, 0, 0.1])
        body.add_joint(type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[1, 0, 0])
        body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.01, 0, 0])
    with pytest.raises(ValueError, match="come in pairs"):
        attach_tactile_pads(spec, ("a",))
    with pytest.raises(ValueError, match="finger geom 'nope' is not in the model"):
        attach_tactile_pads(spec, ("a", "nope"))
    with pytest.raises(ValueError, match="mesh or box finger geom; 'a' has type mjGEOM_SPHERE"):
        attach_tactile_pads(spec, ("a", "b"))


def test_box_fingers_get_pads_on_their_inner_faces():
    from gym_bimanual.sensors.tactile import TactileReader, attach_tactile_pads

    spec = mujoco.MjSpec()
    spec.option.gravity = [0, 0, 0]
    for name, x in (("left", 0.05), ("right", -0.05)):
        body = spec.worldbody.add_body(name=name, pos=[x, 0, 0.1])
        body.add_joint(name=name, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[1, 0, 0])
        body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.005, 0.01, 0.03], mass=0.05)
        spec.add_actuator(target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT).set_to_position(kp=50, kv=2)
    cube = spec.worldbody.add_body(name="cube", pos=[0, 0, 0.1])
    cube.add_freejoint()
    cube.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.02, 0.02, 0.02], mass=0.05)
    attach_tactile_pads(spec, ("left", "right"))
    model = spec.compile()
    data = mujoco.MjData(model)
    reader = TactileReader(model, ("left", "right"))
    mujoco.mj_forward(model, data)
    assert reader.shape == (16, 16, 2) and not reader.read(data).any()
    # pad normals point at the other finger: the pads sit on the faces at x = +-0.045
    for name, x in (("left", 0.045), ("right", -0.045)):
        pad = model.geom(f"{name}_tactile_pad")
        assert data.geom_xpos[pad.id][0] == pytest.approx(x, abs=1e-3)
    data.ctrl[:] = [-0.04, 0.04]  # close on the cube
    for _ in range(300):
        mujoco.mj_step(model, data)
    touch = reader.read(data)
    assert (touch[..., 0] > 0).sum() > 50 and (touch[..., 1] > 0).sum() > 50


# ------------------------------------------------------------------------------------------------- robot scene
def robot_scene(modalities, with_box_in_left_gripper=False):
    """The real robot scene, arms at HOME_QPOS, grippers open; optionally a free box between the left fingers."""
    spec = robot.build_scene()
    box_pose = None
    if with_box_in_left_gripper:
        model0 = spec.compile()
        data0 = mujoco.MjData(model0)
        set_home(model0, data0)
        mujoco.mj_kinematics(model0, data0)
        site = data0.site(robot.TCP_SITES["left"])
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, site.xmat)
        box_pose = np.concatenate([site.xpos - 0.02 * site.xmat.reshape(3, 3)[:, 0], quat])
        body = spec.worldbody.add_body(name="box", pos=box_pose[:3], quat=box_pose[3:], gravcomp=1)
        body.add_freejoint()
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.02, 0.015, 0.02], mass=0.05)
    config = SensorConfig(modalities=modalities)
    SensorSuite.attach(spec, config)
    model = spec.compile()
    data = mujoco.MjData(model)
    set_home(model, data)
    if box_pose is not None:
        data.qpos[model.joint(model.body("box").jntadr[0]).qposadr[0] :][:7] = box_pose
    mujoco.mj_forward(model, data)
    return model, data, config


def set_home(model, data):
    for arm, offset in (("left", 0), ("right", 7)):
        for name, q in zip(robot.ARM_JOINTS[arm], robot.HOME_QPOS[offset : offset + 6]):
            data.qpos[model.joint(name).qposadr[0]] = q
            if model.nu:
                data.ctrl[model.actuator(name).id] = q
        for name in robot.FINGER_JOINTS[arm]:
            data.qpos[model.joint(name).qposadr[0]] = robot.FINGER_CTRL_RANGE[1]
            if model.nu:
                data.ctrl[model.actuator(name).id] = robot.FINGER_CTRL_RANGE[1]


def close_left_gripper(model, data, steps=400):
    for name in robot.FINGER_JOINTS["left"]:
        data.ctrl[model.actuator(name).id] = robot.FINGER_CTRL_RANGE[0]
    for _ in range(steps):
        mujoco.mj_step(model, data)


def test_tactile_zero_in_free_space_nonzero_while_grasping_left_only():
    model, data, config = robot_scene(("tactile",))
    suite = SensorSuite(model, config)
    assert suite._rig is None  # tactile alone renders nothing
    for _ in range(50):
        mujoco.mj_step(model, data)
    free = suite.observe(model, data)["tactile"]
    assert free.shape == (16, 16, 4) and free.dtype == np.float32
    assert not free.any()
    model, data, config = robot_scene(("tactile",), with_box_in_left_gripper=True)
    suite = SensorSuite(model, config)
    close_left_gripper(model, data)
    grasp = suite.observe(model, data)["tactile"]
    lit = (grasp > 0).sum(axis=(0, 1))
    assert lit[0] >= 5 and lit[1] >= 5, lit  # both left-arm fingers feel the box
    assert lit[2] == 0 and lit[3] == 0  # the right arm touches nothing
    assert 0 < grasp.max() < 5.0  # millimetres: skin (0.5 mm) plus a small penetration
    suite.close()


def test_unselected_modalities_cost_nothing():
    model, _, config = robot_scene(("rgb",))
    assert not any(model.sensor(i).name.endswith("_tactile") for i in range(model.nsensor))
    suite = SensorSuite(model, config)
    assert set(suite.observation_space()) == {"pixels"}
    suite.close()


def test_full_suite_observation_matches_its_space():
    model, data, config = robot_scene(("rgb", "pointcloud", "tactile", "semantic"))
    suite = SensorSuite(model, config)
    obs = suite.observe(model, data)
    spaces = suite.observation_space()
    assert set(obs) == set(spaces) == {"pixels", "pointcloud", "tactile", "semantic"}
    for key, space in spaces.items():
        assert space.contains(obs[key]), key
    assert set(obs["pixels"]) == {"top", "left_wrist", "right_wrist"}
    suite.close()
    suite.close()


def test_legacy_tactile_pressure_converts_back_to_penetration_depth():
    from gym_bimanual.sensors.tactile import LEGACY_MAX_DEPTH, depth_from_legacy_pressure

    depth = np.array([0.0, 1e-4, 5e-4, 2e-3, 0.02])
    signed = -depth  # MuJoCo's signed distance: negative inside the touching geom
    pressure = signed / (LEGACY_MAX_DEPTH - signed)  # MuJoCo < 3.9's tactile reading
    np.testing.assert_allclose(depth_from_legacy_pressure(pressure), depth, rtol=1e-12, atol=1e-15)
    assert not np.signbit(depth_from_legacy_pressure(np.zeros(3))).any()  # free space reads +0
    two_geoms = pressure[2] + pressure[3]  # two geoms reaching one taxel: their pressures add up
    assert depth_from_legacy_pressure(np.array([two_geoms]))[0] >= depth[3]
