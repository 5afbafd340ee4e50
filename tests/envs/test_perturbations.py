"""Each perturbation changes exactly what it claims, reproducibly by seed."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import gym_bimanual  # noqa: F401  (registers the tasks)
import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gym_bimanual.perturbations import Perturbations
from gym_bimanual.sensors import SensorConfig, SensorSuite


def scene() -> mujoco.MjModel:
    """Table, a light, a free cube and two cameras looking down."""
    spec = mujoco.MjSpec()
    spec.worldbody.add_light(name="key", pos=[0, 0, 2], dir=[0, 0, -1], diffuse=[0.8, 0.8, 0.8])
    spec.worldbody.add_geom(
        name="table",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.6, 0.4, 0.02],
        pos=[0, 0, -0.02],
    )
    spec.worldbody.add_camera(name="top", pos=[0, 0, 1.0], xyaxes=[1, 0, 0, 0, 1, 0], fovy=40)
    spec.worldbody.add_camera(name="side", pos=[0, -1.0, 0.5], xyaxes=[1, 0, 0, 0, 0.5, 1], fovy=45)
    cube = spec.worldbody.add_body(name="cube", pos=[0, 0, 0.03])
    cube.add_freejoint()
    cube.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.03] * 3, rgba=[1, 0, 0, 1], mass=0.1)
    return spec.compile()


def fake_obs(seed=0):
    rng = np.random.default_rng(seed)
    return {
        "agent_pos": rng.normal(size=14).astype(np.float32),
        "pixels": {c: rng.integers(0, 255, (96, 128, 3), dtype=np.uint8) for c in ("top", "left_wrist")},
        "pointcloud": rng.normal(size=(512, 6)).astype(np.float32),
        "tactile": rng.uniform(0.1, 1.0, (16, 16, 4)).astype(np.float32),
        "semantic": rng.normal(size=(512, 6)).astype(np.float32),
    }


def perturbed(config, obs, seed=0):
    p = Perturbations(config, seed)
    model = scene()
    p.on_reset(model, mujoco.MjData(model))
    return p, p.on_observation(obs)


def assert_unchanged(before, after, except_keys):
    for key in set(before) - set(except_keys):
        if key == "pixels":
            for cam in before[key]:
                np.testing.assert_array_equal(before[key][cam], after[key][cam])
        else:
            np.testing.assert_array_equal(before[key], after[key])


def test_occlusion_paints_only_the_patch_of_one_camera():
    obs = fake_obs()
    original = fake_obs()
    p, out = perturbed(
        {"occlusion_patch": {"camera": "top", "size": 0.25, "color": [255, 0, 255]}},
        obs,
    )
    mask = p.excluded_pixels((96, 128))["top"]
    assert mask.sum() == 24 * 32
    assert np.all(out["pixels"]["top"][mask] == [255, 0, 255])
    np.testing.assert_array_equal(out["pixels"]["top"][~mask], obs["pixels"]["top"][~mask])
    assert_unchanged(original, obs, except_keys=())  # the input observation itself is not modified
    assert_unchanged(obs, out, except_keys=("pixels",))
    np.testing.assert_array_equal(out["pixels"]["left_wrist"], obs["pixels"]["left_wrist"])
    # reproducible by seed, random across seeds
    again = perturbed({"occlusion_patch": {"camera": "top"}}, obs, seed=0)[0].excluded_pixels((96, 128))["top"]
    other = perturbed({"occlusion_patch": {"camera": "top"}}, obs, seed=1)[0].excluded_pixels((96, 128))["top"]
    first = perturbed({"occlusion_patch": {"camera": "top"}}, obs, seed=0)[0].excluded_pixels((96, 128))["top"]
    np.testing.assert_array_equal(again, first)
    assert not np.array_equal(first, other)


def test_occluded_pixels_leave_the_point_cloud():
    model = scene()
    data = mujoco.MjData(model)
    p = Perturbations({"occlusion_patch": {"camera": "top", "size": 0.5, "center": [0.5, 0.75]}}, 0)
    p.on_reset(model, data)
    mujoco.mj_forward(model, data)
    box = ((-0.5, -0.4, -0.01), (0.5, 0.4, 0.5))
    suite = SensorSuite(
        model,
        SensorConfig(cameras=("top",), modalities=("pointcloud",), workspace_box=box),
    )
    clean = suite.observe(model, data)["pointcloud"]
    occluded = suite.observe(model, data, excluded_pixels=p.excluded_pixels((96, 128)))["pointcloud"]
    suite.close()
    # the patch covers image columns 64..128 and rows 24..72: world x > 0 and |y| < ~0.09 for this camera
    hidden = lambda c: (c[:, 0] > 0.01) & (np.abs(c[:, 1]) < 0.08)
    assert hidden(clean).sum() > 10
    assert hidden(occluded).sum() == 0


def test_tactile_failure_touches_only_that_arms_two_channels():
    obs = fake_obs()
    _, out = perturbed({"tactile_failure": {"arm": "left", "mode": "zeros"}}, obs)
    assert not out["tactile"][..., :2].any()
    np.testing.assert_array_equal(out["tactile"][..., 2:], obs["tactile"][..., 2:])
    assert_unchanged(obs, out, except_keys=("tactile",))
    _, noisy = perturbed(
        {"tactile_failure": {"arm": "right", "mode": "noise", "noise_mm": 2.0}},
        obs,
        seed=3,
    )
    np.testing.assert_array_equal(noisy["tactile"][..., :2], obs["tactile"][..., :2])
    assert np.all(noisy["tactile"][..., 2:] >= 0) and not np.allclose(
        noisy["tactile"][..., 2:], obs["tactile"][..., 2:]
    )
    _, again = perturbed(
        {"tactile_failure": {"arm": "right", "mode": "noise", "noise_mm": 2.0}},
        obs,
        seed=3,
    )
    np.testing.assert_array_equal(noisy["tactile"], again["tactile"])


def test_drop_modality_zeros_or_nans_one_key():
    obs = fake_obs()
    _, out = perturbed({"drop_modality": "pointcloud"}, obs)
    assert not out["pointcloud"].any()
    assert_unchanged(obs, out, except_keys=("pointcloud",))
    _, out = perturbed({"drop_modality": {"name": "tactile", "fill": "nan"}}, obs)
    assert np.isnan(out["tactile"]).all()
    assert_unchanged(obs, out, except_keys=("tactile",))
    _, out = perturbed({"drop_modality": "rgb"}, obs)
    assert all(not img.any() for img in out["pixels"].values())
    assert_unchanged(obs, out, except_keys=("pixels",))
    with pytest.raises(ValueError, match="uint8"):
        Perturbations({"drop_modality": {"name": "rgb", "fill": "nan"}}, 0)
    p = Perturbations({"drop_modality": "semantic"}, 0)
    with pytest.raises(ValueError, match="needs observation 'semantic'"):
        p.on_observation({"agent_pos": obs["agent_pos"]})


def test_viewpoint_shift_moves_one_camera_by_the_set_amount_without_accumulating():
    model = scene()
    data = mujoco.MjData(model)
    top, side = model.camera("top").id, model.camera("side").id
    pos0, quat0, side0 = (
        model.cam_pos[top].copy(),
        model.cam_quat[top].copy(),
        model.cam_pos[side].copy(),
    )
    for seed in (0, 1):  # a fresh instance per episode, as the environment makes them
        Perturbations(
            {
                "viewpoint_shift": {
                    "camera": "top",
                    "translation": 0.03,
                    "rotation_deg": 3.0,
                }
            },
            seed,
        ).on_reset(model, data)
        assert np.linalg.norm(model.cam_pos[top] - pos0) == pytest.approx(0.03)
        angle = 2 * np.degrees(np.arccos(min(1.0, abs(float(model.cam_quat[top] @ quat0)))))
        assert angle == pytest.approx(3.0, abs=1e-6)
        np.testing.assert_array_equal(model.cam_pos[side], side0)
    Perturbations({}, 0).on_reset(model, data)  # no perturbation: nominal again
    np.testing.assert_array_equal(model.cam_pos[top], pos0)


def test_lighting_changes_brightness_not_geometry():
    model = scene()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    config = SensorConfig(
        cameras=("top",),
        modalities=("rgb", "pointcloud"),
        workspace_box=((-1, -1, -0.01), (1, 1, 1)),
    )
    suite = SensorSuite(model, config)
    clean = suite.observe(model, data)
    p = Perturbations({"lighting": {"brightness": [0.3, 0.5]}}, 0)
    p.on_reset(model, data)
    assert 0.3 <= p.brightness <= 0.5
    np.testing.assert_allclose(model.light_diffuse[0], 0.8 * p.brightness, rtol=1e-6)
    dim = suite.observe(model, data)
    suite.close()
    assert dim["pixels"]["top"].mean() < 0.8 * clean["pixels"]["top"].mean()
    np.testing.assert_array_equal(dim["pointcloud"][:, :3], clean["pointcloud"][:, :3])


def test_push_kicks_the_object_once_at_its_step():
    model = scene()
    data = mujoco.MjData(model)
    p = Perturbations({"push": {"step": 2, "speed": 0.4}}, 0, default_push_body="cube")
    p.on_reset(model, data)
    dof = model.jnt_dofadr[model.body("cube").jntadr[0]]
    for step in range(4):
        before = data.qvel[dof : dof + 6].copy()
        p.on_step(model, data, step)
        p.on_step(model, data, step)  # several physics sub-steps per control step
        delta = data.qvel[dof : dof + 6] - before
        if step == 2:
            assert np.linalg.norm(delta[:3]) == pytest.approx(0.4) and delta[2] == 0 and not delta[3:].any()
        else:
            assert not delta.any()
    with pytest.raises(ValueError, match="no free joint"):
        Perturbations({"push": {"body": "world"}}, 0).on_reset(model, data)


def test_bad_configs_name_the_problem():
    with pytest.raises(ValueError, match="unknown perturbations \\['earthquake'\\]"):
        Perturbations({"earthquake": {}}, 0)
    with pytest.raises(ValueError, match="unknown settings \\['hand'\\]"):
        Perturbations({"tactile_failure": {"hand": "left"}}, 0)
    with pytest.raises(ValueError, match="'left' or 'right'"):
        Perturbations({"tactile_failure": {"arm": "middle"}}, 0)
    with pytest.raises(ValueError, match="push needs a body"):
        Perturbations({"push": {}}, 0)
    with pytest.raises(ValueError, match="unknown camera 'nope'"):
        model = scene()
        Perturbations({"viewpoint_shift": {"camera": "nope"}}, 0).on_reset(model, mujoco.MjData(model))


def test_through_the_env_perturbations_are_reproducible_by_seed():
    config = {"occlusion_patch": {"camera": "top", "size": 0.4}, "tactile_failure": {"arm": "right", "mode": "noise"}}
    env = gym.make(
        "gym_bimanual/LiftTray-v0", cameras=("top",), image_size=(48, 64), num_points=64, perturbations=config
    )
    first, _ = env.reset(seed=4)
    again, _ = env.reset(seed=4)
    other, _ = env.reset(seed=5)
    env.close()
    np.testing.assert_array_equal(first["pixels"]["top"], again["pixels"]["top"])
    np.testing.assert_array_equal(first["tactile"], again["tactile"])
    assert not np.array_equal(first["pixels"]["top"], other["pixels"]["top"])
    assert (first["pixels"]["top"] == 0).all(axis=-1).sum() >= round(0.4 * 48) * round(0.4 * 64)
    assert first["tactile"][..., 2:].any() and not first["tactile"][..., :2].any()  # open grippers: only noise


def test_each_perturbation_class_carries_its_behaviour():
    from gym_bimanual.perturbations import (
        KINDS,
        DropModality,
        Perturbation,
        TactileFailure,
    )

    assert all(issubclass(kind, Perturbation) for kind in KINDS.values())
    obs = fake_obs()
    out = TactileFailure(arm="left").on_observation(obs, {}, np.random.default_rng(0))
    assert np.all(out["tactile"][..., :2] == 0) and np.array_equal(out["tactile"][..., 2:], obs["tactile"][..., 2:])
    assert np.isnan(DropModality("pointcloud", "nan").on_observation(obs, {}, None)["pointcloud"]).all()
    assert out["pixels"] is obs["pixels"]  # untouched entries are shared, not copied


def test_hooks_run_in_a_fixed_order_whatever_the_config_order():
    one = {"lighting": {}, "occlusion_patch": {"camera": "top"}, "viewpoint_shift": {"camera": "side"}}
    two = dict(reversed(list(one.items())))
    draws = []
    for config in (one, two):
        p = Perturbations(config, 5)
        model = scene()
        p.on_reset(model, mujoco.MjData(model))
        draws.append((p.brightness, p.excluded_pixels((96, 128))["top"].copy(), model.cam_pos.copy()))
    assert draws[0][0] == draws[1][0]
    np.testing.assert_array_equal(draws[0][1], draws[1][1])
    np.testing.assert_array_equal(draws[0][2], draws[1][2])
