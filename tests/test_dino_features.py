"""DINO point features (lerobot_hemidiff.perception.dino): a tiny randomly initialised Dinov2Model built from a
config, on rendered gym_bimanual frames; offline, CPU."""

import json

import gym_bimanual  # noqa: F401
import gymnasium as gym
import numpy as np
import pyarrow.parquet as pq
import pytest
import torch
from gym_bimanual.sensors.pointcloud import camera_points

from lerobot_hemidiff.cli.demos import main as demos
from lerobot_hemidiff.env_config import BimanualEnvConfig
from lerobot_hemidiff.perception import dino

transformers = pytest.importorskip("transformers")

MODALITIES = ("pointcloud", "dino")
POINTS = 48


def tiny_weights(path, seed=0):
    """A 2-layer, 32-wide Dinov2Model with 14-pixel patches, saved as a local weights directory."""
    torch.manual_seed(seed)
    config = transformers.Dinov2Config(
        hidden_size=32,
        num_hidden_layers=2,
        num_attention_heads=2,
        intermediate_size=64,
        patch_size=14,
        image_size=98,
    )
    transformers.Dinov2Model(config).save_pretrained(path)
    return str(path)


@pytest.fixture(scope="module")
def weights(tmp_path_factory):
    return tiny_weights(tmp_path_factory.mktemp("dino") / "tiny")


def make_env(**kwargs):
    return gym.make(
        "gym_bimanual/LiftTray-v0",
        modalities=dino.env_modalities(MODALITIES),
        num_points=POINTS,
        **kwargs,
    )


def hand_bilinear(grid: np.ndarray, u: float, v: float, image_size) -> np.ndarray:
    """Bilinear interpolation of a (D, h, w) grid of patch centres spanning an (H, W) image, at pixel (u, v)."""
    (height, width), (_, h, w) = image_size, grid.shape
    x = np.clip((u + 0.5) * w / width - 0.5, 0, w - 1)
    y = np.clip((v + 0.5) * h / height - 0.5, 0, h - 1)
    x0, y0 = int(np.floor(x)), int(np.floor(y))
    x1, y1 = min(x0 + 1, w - 1), min(y0 + 1, h - 1)
    ax, ay = x - x0, y - y0
    return (1 - ay) * ((1 - ax) * grid[:, y0, x0] + ax * grid[:, y0, x1]) + ay * (
        (1 - ax) * grid[:, y1, x0] + ax * grid[:, y1, x1]
    )


def test_a_points_feature_is_the_patch_feature_bilinearly_sampled_at_the_pixel_it_came_from(
    weights,
):
    env = make_env()
    obs, _ = env.reset(seed=3)
    base = env.unwrapped
    features = dino.DinoFeatures.load(weights)
    (intrinsics, pose) = base.camera_geometry()["top"]
    depth = obs["depth"]["top"]
    # points back-projected from known pixels of the top camera: their pixel is known without any projection
    rows, cols = np.array([5, 40, 47, 90, 0, 95]), np.array([7, 64, 70, 120, 0, 127])
    xyz = camera_points(base.model, base.data, base.sensors._rig.camera_ids["top"], depth).reshape(*depth.shape, 3)
    xyz = xyz[rows, cols]
    view = dino.CameraView(obs["pixels"]["top"], depth, intrinsics, pose)
    got = features.point_features(xyz, [view])
    grid = features.patch_grids(obs["pixels"]["top"][None])[0].numpy()
    assert grid.shape == (32, 7, 9)  # 96 x 128 -> 98 x 126 input -> 7 x 9 patches
    want = np.stack([hand_bilinear(grid, c, r, depth.shape) for r, c in zip(rows, cols, strict=True)])
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)
    assert np.abs(want[0] - want[1]).max() > 1e-3  # the grid is not constant, so the check has teeth
    env.close()


def test_fusion_averages_the_cameras_that_see_a_point_and_ignores_occluded_ones(
    weights,
):
    env = make_env()
    obs, _ = env.reset(seed=0)
    base = env.unwrapped
    features = dino.DinoFeatures.load(weights)
    geometry = base.camera_geometry()
    views = [dino.CameraView(obs["pixels"][c], obs["depth"][c], *geometry[c]) for c in base.cameras]
    xyz = obs["pointcloud"][:, :3]
    fused = features.point_features(xyz, views)
    per_camera, seen = [], []
    for view in views:
        uv, z = dino.pixels_of(xyz, view)
        seen.append(dino.visible(uv, z, view.depth))
        per_camera.append(features.point_features(xyz, [view]))
    seen = np.stack(seen)
    assert seen.any(axis=0).all()  # every sampled point came from some camera's pixel
    assert (seen.sum(axis=0) > 1).any()
    want = sum(f * s[:, None] for f, s in zip(per_camera, seen, strict=True)) / seen.sum(axis=0)[:, None]
    np.testing.assert_allclose(fused, want, rtol=1e-5, atol=1e-5)
    hidden = dino.CameraView(
        views[0].rgb,
        np.full_like(views[0].depth, 0.01),
        views[0].intrinsics,
        views[0].pose,
    )
    assert not features.point_features(xyz, [hidden]).any()  # a wall 1 cm in front of the camera hides everything
    env.close()


def test_pca_projection_is_the_top_principal_directions():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(400, 6)) * np.array([5, 3, 1, 0.5, 0.2, 0.1]) + 2.0
    fake = type(
        "Fake",
        (),
        {
            "weights": "w",
            "fingerprint": "f",
            "input_size_for": lambda self, s: (14, 14),
        },
    )()
    projection = dino.Projection.fit(x, 3, fake, (96, 128), ("top",))
    _, _, vh = np.linalg.svd(x - x.mean(axis=0), full_matrices=False)
    np.testing.assert_allclose(np.abs(projection.components), np.abs(vh[:3].T), atol=1e-5)
    np.testing.assert_allclose(projection.components.T @ projection.components, np.eye(3), atol=1e-5)
    np.testing.assert_allclose(
        projection(x),
        (x - x.mean(axis=0)) @ projection.components,
        rtol=1e-4,
        atol=1e-4,
    )


def test_the_pipeline_end_to_end_gives_the_semantic_experts_input(weights):
    env = dino.wrap(make_env(), MODALITIES, weights, None)
    projection = env.fit_projection([0, 1])
    assert projection.channels == dino.DEFAULT_CHANNELS and projection.weights_sha256 == env.dino.fingerprint
    obs, _ = env.reset(seed=2)
    assert set(obs) == {
        "agent_pos",
        "pointcloud",
        "semantic",
    }  # depth and pixels were only for the features
    assert obs["semantic"].shape == (POINTS, 3 + dino.DEFAULT_CHANNELS)
    assert env.observation_space["semantic"].shape == obs["semantic"].shape
    np.testing.assert_array_equal(obs["semantic"][:, :3], obs["pointcloud"][:, :3])
    assert np.isfinite(obs["semantic"]).all() and obs["semantic"][:, 3:].std(axis=0).min() > 0
    obs, *_ = env.step(env.action_space.sample() * 0 + env.unwrapped.joint_positions().astype(np.float32))
    assert obs["semantic"].shape == (POINTS, 3 + dino.DEFAULT_CHANNELS)
    env.close()


def record(root, weights, episodes):
    args = [
        "--task",
        "LiftTray-v0",
        "--episodes",
        str(episodes),
        "--root",
        str(root),
        "--num-points",
        str(POINTS),
        "--modalities",
        *MODALITIES,
        "--max-attempts",
        "3",
    ]
    return demos(args + (["--dino-weights", weights] if weights else []))


def test_the_projection_is_fitted_once_stored_with_the_dataset_and_reused_at_evaluation(weights, tmp_path, capsys):
    root = tmp_path / "ds"
    assert record(root, weights, 1) == 0
    assert "ms per camera frame" in json.loads(capsys.readouterr().out.strip().splitlines()[-1])["dino"]
    stored = (root / dino.PROJECTION_FILE).read_bytes()
    info = json.loads((root / "meta" / "info.json").read_text())
    assert info["features"]["observation.semantic"]["shape"] == [POINTS, 6]
    assert record(root, None, 2) == 0  # appending: the weights come from the stored projection, not refitted
    assert (root / dino.PROJECTION_FILE).read_bytes() == stored
    journal = json.loads((root / "meta" / "hemidiff_journal.json").read_text())
    assert dino.PROJECTION_FILE in journal["files"]  # a roll-back keeps it

    rows = [r for f in (root / "data").rglob("*.parquet") for r in pq.read_table(f).to_pylist()]
    first = next(r for r in rows if r["episode_index"] == 0 and r["frame_index"] == 0)
    assert journal["saved"][0]["seed"] == 0
    cfg = BimanualEnvConfig(modalities=list(MODALITIES), num_points=POINTS, dino_projection=str(root))
    assert cfg.features["semantic"].shape == (POINTS, 6)
    vec = cfg.create_envs(1)["bimanual"][0]
    obs, _ = vec.reset(seed=[0])  # the first demonstration's seed: the same frame, the same features
    np.testing.assert_allclose(obs["semantic"][0], np.array(first["observation.semantic"]), atol=1e-5)
    vec.close()


def test_other_weights_than_the_projections_raise(weights, tmp_path):
    root = tmp_path / "ds"
    assert record(root, weights, 1) == 0
    other = tiny_weights(tmp_path / "other", seed=1)
    with pytest.raises(dino.DinoMismatchError, match="fitted with weights .* but the weights given"):
        dino.wrap(make_env(), MODALITIES, other, root)
    cfg = BimanualEnvConfig(
        modalities=list(MODALITIES),
        num_points=POINTS,
        dino_projection=str(root),
        dino_weights=other,
    )
    with pytest.raises(dino.DinoMismatchError):
        cfg.create_envs(1)
    with pytest.raises(
        dino.DinoMismatchError,
        match=r"image size \(96, 128\), this setting has \(64, 64\)",
    ):
        dino.wrap(make_env(image_size=(64, 64)), MODALITIES, weights, root)


def test_a_dataset_never_mixes_dino_and_segmentation_features(weights, tmp_path):
    root = tmp_path / "ds"
    assert record(root, weights, 1) == 0
    with pytest.raises(ValueError, match="holds observation.semantic from DINO features"):
        demos(["--task", "LiftTray-v0", "--episodes", "2", "--root", str(root), "--modalities", "semantic"])
    (root / dino.PROJECTION_FILE).unlink()  # as a dataset recorded with the segmentation stand-in
    with pytest.raises(ValueError, match="holds observation.semantic from the simulator's segmentation"):
        record(root, weights, 2)


def test_missing_weights_or_projection_raise_naming_the_path(weights, tmp_path):
    with pytest.raises(FileNotFoundError, match="no config.json"):
        dino.load_model(str(tmp_path))
    with pytest.raises(FileNotFoundError, match="'nobody/no-such-dinov2'.*downloads are off"):
        dino.load_model("nobody/no-such-dinov2")
    with pytest.raises(FileNotFoundError, match=f"no DINO projection at {tmp_path}"):
        dino.Projection.load(tmp_path)
    broken = tmp_path / "broken.safetensors"
    broken.write_bytes(b"not a safetensors file")
    with pytest.raises(ValueError, match=f"cannot read DINO projection {broken}"):
        dino.Projection.load(broken)
    with pytest.raises(ValueError, match="set --env.dino_projection"):
        BimanualEnvConfig(modalities=list(MODALITIES))
    with pytest.raises(ValueError, match="'dino' and 'semantic' both produce"):
        BimanualEnvConfig(modalities=["semantic", "dino"], dino_projection=str(broken))


def test_real_camera_lifting_backprojects_like_the_simulator_and_feeds_the_same_features(weights):
    env = make_env()
    obs, _ = env.reset(seed=1)
    base = env.unwrapped
    geometry = base.camera_geometry()
    views = [dino.CameraView(obs["pixels"][c], obs["depth"][c], *geometry[c]) for c in base.cameras]
    for cam, view in zip(base.cameras, views, strict=True):
        sim = camera_points(base.model, base.data, base.sensors._rig.camera_ids[cam], view.depth)
        np.testing.assert_allclose(dino.backproject(view), sim, atol=1e-9)
    xyz = dino.rgbd_points(views, POINTS, base.sensors.config.workspace_box)
    assert xyz.shape == (POINTS, 3)
    features = dino.DinoFeatures.load(weights).point_features(xyz, views)
    assert features.shape == (POINTS, 32) and np.abs(features).sum(axis=1).min() > 0  # every point seen
    env.close()
