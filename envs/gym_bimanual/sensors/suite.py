"""The sensor suite the base environment uses: cameras, point cloud, tactile pads and semantic points.

Usage (see ``docs/interfaces.md`` for the observation layout)::

    SensorSuite.attach(spec, config)          # before spec.compile(): adds the tactile pads (if selected)
    suite = SensorSuite(model, config)
    suite.observation_space()                 # {"pixels": Dict, "pointcloud": Box, "tactile": Box, "semantic": Box}
    suite.observe(model, data, excluded_pixels={"top": mask})   # mask: bool (H, W), pixels left out of the cloud
    suite.camera_geometry(data)               # {camera: (K, world-from-camera pose)}, OpenCV axes
    suite.close()

An unselected modality costs nothing: no pads without ``tactile``, no depth without ``pointcloud``/``semantic``,
no segmentation pass without ``semantic``, no renderer when only ``tactile`` is selected (``env.render()`` has
its own, at ``render_size``).
``pointcloud`` and ``semantic`` share the same sampled points.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import mujoco
import numpy as np

from gym_bimanual import constants, robot
from gym_bimanual.sensors.cameras import CameraRig, camera_id, far_plane
from gym_bimanual.sensors.pointcloud import (
    camera_extrinsics,
    camera_intrinsics,
    camera_points,
    farthest_point_sample,
    in_box,
    valid_pixels,
)
from gym_bimanual.sensors.semantic import SEMANTIC_CHANNELS, SemanticLabeler
from gym_bimanual.sensors.tactile import RESOLUTION, TactileReader, attach_tactile_pads

MODALITIES = ("rgb", "pointcloud", "tactile", "semantic")
"""Modalities a suite can produce (the robot state is the base environment's)."""
EXTRA_MODALITIES = ("depth",)
"""Selectable, never a default: ``depth``, the per-camera depth images (for RGB-D consumers such as the DINO point
features of ``lerobot_hemidiff.perception.dino``)."""
CAMERA_MODALITIES = ("rgb", "pointcloud", "semantic", "depth")


@dataclass(frozen=True)
class SensorConfig:
    """What the suite observes."""

    cameras: tuple[str, ...] = constants.CAMERAS
    """Camera names (images, and the views fused into the point cloud)."""
    image_size: tuple[int, int] = constants.IMAGE_SIZE
    """Rendered image (height, width) in pixels."""
    modalities: tuple[str, ...] = MODALITIES
    """Selected subset of ``MODALITIES``."""
    num_points: int = constants.NUM_POINTS
    """Points in the point cloud / semantic cloud after farthest-point sampling."""
    workspace_box: tuple[tuple[float, float, float], tuple[float, float, float]] = constants.WORKSPACE_BOX
    """World-frame crop box ``(min xyz, max xyz)`` in metres for the point cloud."""
    finger_geoms: tuple[str, ...] = robot.FINGER_COLLISION_GEOMS
    """Finger collision geoms that get tactile pads, in output channel order (two per gripper)."""
    visible_groups: tuple[int, ...] = (0, 2)
    """Geom groups the cameras draw (0: collision geoms, table, objects; 1: the robot's duplicate visual meshes)."""
    convex_hulls: bool = True
    """Draw meshes as their convex hulls (MuJoCo's collision shapes): ~10x faster than the full visual meshes."""

    def __post_init__(self):
        for name in (
            "cameras",
            "image_size",
            "modalities",
            "finger_geoms",
            "visible_groups",
        ):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        object.__setattr__(
            self,
            "workspace_box",
            (tuple(self.workspace_box[0]), tuple(self.workspace_box[1])),
        )
        unknown = [m for m in self.modalities if m not in MODALITIES + EXTRA_MODALITIES]
        if unknown:
            raise ValueError(f"unknown modalities {unknown}; choose from {list(MODALITIES + EXTRA_MODALITIES)}")
        if any(m in CAMERA_MODALITIES for m in self.modalities) and not self.cameras:
            raise ValueError(f"modalities {list(self.modalities)} need at least one camera")
        if len(self.image_size) != 2 or min(self.image_size) <= 0:
            raise ValueError(f"image_size must be (height, width) > 0, got {self.image_size}")
        if self.num_points <= 0:
            raise ValueError(f"num_points must be positive, got {self.num_points}")
        low, high = np.asarray(self.workspace_box[0]), np.asarray(self.workspace_box[1])
        if low.shape != (3,) or high.shape != (3,) or np.any(low >= high):
            raise ValueError(
                f"workspace_box must be ((x0, y0, z0), (x1, y1, z1)) with min < max, got {self.workspace_box}"
            )


def observation_space(c: SensorConfig) -> dict[str, gym.Space]:
    """Spaces of the modalities ``c`` selects, keyed as in the observation; needs no model (the LeRobot env
    config derives its features from it)."""
    n = c.num_points
    # xyz lies in the crop box (or is all zeros when nothing was seen)
    xyz_low = np.minimum(np.asarray(c.workspace_box[0], np.float32), 0)
    xyz_high = np.maximum(np.asarray(c.workspace_box[1], np.float32), 0)
    spaces: dict[str, gym.Space] = {}
    if "rgb" in c.modalities:
        spaces["pixels"] = gym.spaces.Dict(
            {cam: gym.spaces.Box(0, 255, (*c.image_size, 3), dtype=np.uint8) for cam in c.cameras}
        )
    if "pointcloud" in c.modalities:
        low = np.concatenate([xyz_low, np.zeros(3)]).astype(np.float32)
        high = np.concatenate([xyz_high, np.ones(3)]).astype(np.float32)
        spaces["pointcloud"] = gym.spaces.Box(np.tile(low, (n, 1)), np.tile(high, (n, 1)), dtype=np.float32)
    if "tactile" in c.modalities:
        shape = (RESOLUTION, RESOLUTION, len(c.finger_geoms))
        spaces["tactile"] = gym.spaces.Box(0.0, np.inf, shape, dtype=np.float32)
    if "semantic" in c.modalities:
        low = np.concatenate([xyz_low, -np.ones(SEMANTIC_CHANNELS)]).astype(np.float32)
        high = np.concatenate([xyz_high, np.ones(SEMANTIC_CHANNELS)]).astype(np.float32)
        spaces["semantic"] = gym.spaces.Box(np.tile(low, (n, 1)), np.tile(high, (n, 1)), dtype=np.float32)
    if "depth" in c.modalities:
        spaces["depth"] = gym.spaces.Dict(
            {cam: gym.spaces.Box(0.0, np.inf, tuple(c.image_size), dtype=np.float32) for cam in c.cameras}
        )
    return spaces


class SensorSuite:
    """Computes the selected modalities from a MuJoCo model and data."""

    @staticmethod
    def attach(spec: mujoco.MjSpec, config: SensorConfig) -> None:
        """Edit ``spec`` before compilation: tactile pads and sensors on the finger geoms when ``tactile`` is on."""
        if "tactile" in config.modalities:
            attach_tactile_pads(spec, config.finger_geoms)

    def __init__(self, model: mujoco.MjModel, config: SensorConfig):
        self.config = config
        selected = set(config.modalities)
        self._want_rgb = bool(selected & {"rgb", "pointcloud"})
        self._want_depth = bool(selected & {"pointcloud", "semantic", "depth"})
        self._want_segmentation = "semantic" in selected
        self._model = model
        self._uses_cameras = bool(selected & set(CAMERA_MODALITIES))
        self._rig = self._make_rig(config.cameras) if self._uses_cameras else None
        self._tactile = TactileReader(model, config.finger_geoms) if "tactile" in selected else None
        self._labeler = SemanticLabeler(model) if self._want_segmentation else None
        self._far = far_plane(model)

    def _make_rig(self, cameras: tuple[str, ...]) -> CameraRig:
        c = self.config
        return CameraRig(self._model, cameras, c.image_size, c.visible_groups, c.convex_hulls)

    def observation_space(self) -> dict[str, gym.Space]:
        """Spaces of the selected modalities, keyed as in the observation (:func:`observation_space`)."""
        return observation_space(self.config)

    def observe(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        excluded_pixels: dict[str, np.ndarray] | None = None,
    ) -> dict:
        """The selected modalities for the current ``data`` (after ``mj_forward``/``mj_step``).

        ``excluded_pixels`` maps a camera to a bool (H, W) mask of pixels to leave out of the point cloud (an
        occluded region); the images themselves are not touched here."""
        excluded_pixels = excluded_pixels or {}
        unknown = sorted(set(excluded_pixels) - set(self.config.cameras))
        if unknown:
            raise ValueError(
                f"excluded_pixels names cameras {unknown} that are not observed {list(self.config.cameras)}"
            )
        c = self.config
        obs: dict = {}
        if self._uses_cameras:
            pixels, depths, xyz, colours, geoms = {}, {}, [], [], []
            for cam in c.cameras:
                frame = self._rig.render(
                    data,
                    cam,
                    rgb=self._want_rgb,
                    depth=self._want_depth,
                    segmentation=self._want_segmentation,
                )
                if "rgb" in c.modalities:
                    pixels[cam] = frame.rgb
                if "depth" in c.modalities:
                    depths[cam] = frame.depth
                if self._want_depth:
                    points = camera_points(model, data, self._rig.camera_ids[cam], frame.depth)
                    keep = valid_pixels(frame.depth, self._far, excluded_pixels.get(cam))
                    keep &= in_box(points, c.workspace_box)
                    xyz.append(points[keep])
                    if frame.rgb is not None:
                        colours.append(frame.rgb.reshape(-1, 3)[keep])
                    if frame.segmentation is not None:
                        geoms.append(frame.segmentation.reshape(-1)[keep])
            if pixels:
                obs["pixels"] = pixels
            if depths:
                obs["depth"] = depths
            if self._want_depth:
                obs.update(self._clouds(np.concatenate(xyz), colours, geoms))
        if self._tactile is not None:
            obs["tactile"] = self._tactile.read(data)
        return obs

    def _clouds(self, xyz: np.ndarray, colours: list[np.ndarray], geoms: list[np.ndarray]) -> dict:
        c, n = self.config, self.config.num_points
        out = {}
        if len(xyz) == 0:
            xyz_s = np.zeros((n, 3), np.float32)
            idx = None
        else:
            idx = farthest_point_sample(xyz, n)
            xyz_s = np.clip(xyz[idx].astype(np.float32), *np.asarray(c.workspace_box, np.float32))
        if "pointcloud" in c.modalities:
            rgb = np.zeros((n, 3), np.float32) if idx is None else np.concatenate(colours)[idx] / np.float32(255)
            out["pointcloud"] = np.concatenate([xyz_s, rgb.astype(np.float32)], axis=1)
        if "semantic" in c.modalities:
            sem = (
                np.zeros((n, SEMANTIC_CHANNELS), np.float32)
                if idx is None
                else self._labeler.channels(np.concatenate(geoms)[idx])
            )
            out["semantic"] = np.concatenate([xyz_s, sem], axis=1)
        return out

    def camera_geometry(self, data: mujoco.MjData) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Per observed camera: (K (3, 3) OpenCV intrinsics at the image size, world-from-camera (4, 4) pose in
        OpenCV axes) for the current ``data``; what lifts a pixel of ``pixels`` / ``depth`` to the world frame."""
        ids = {cam: camera_id(self._model, cam) for cam in self.config.cameras}
        return {
            cam: (camera_intrinsics(self._model, i, self.config.image_size), camera_extrinsics(data, i))
            for cam, i in ids.items()
        }

    def close(self) -> None:
        """Release the renderer (safe to call twice)."""
        if self._rig is not None:
            self._rig.close()
            self._rig = None
