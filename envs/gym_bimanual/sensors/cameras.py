"""Offscreen camera rendering: one shared ``mujoco.Renderer`` for every camera.

Speed on a CPU comes from two settings: no multisampling
(``model.vis.quality.offsamples = 0`` before the renderer exists) and no shadows (``mjRND_SHADOW`` cleared after
every ``update_scene``), and drawing collision geometry only: the ViperX/ALOHA visual meshes duplicate the
collision meshes (330k triangles, ~10x the cost of everything else), so by default only geom groups 0 and 2
are drawn and meshes are drawn as their convex hulls (what MuJoCo collides), a few hundred triangles each.
Colour and depth come from ONE render pass (``mjr_readPixels`` reads both buffers);
segmentation needs a second pass with MuJoCo's segment/ID-colour flags, done by ``mujoco.Renderer`` itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np


@dataclass
class CameraFrame:
    """What one camera saw; a field is ``None`` when it was not asked for."""

    rgb: np.ndarray | None = None
    """uint8 (H, W, 3) colour image."""
    depth: np.ndarray | None = None
    """float32 (H, W) distance along the camera's viewing axis in metres (the far plane where nothing was hit)."""
    segmentation: np.ndarray | None = None
    """int32 (H, W) geom id per pixel, -1 where no geom was hit."""


def camera_id(model: mujoco.MjModel, name: str) -> int:
    """Id of camera ``name``; ``ValueError`` listing the model's cameras if it has none of that name."""
    cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name)
    if cam < 0:
        known = [model.camera(i).name for i in range(model.ncam)]
        raise ValueError(f"unknown camera {name!r}; the model has cameras {known}")
    return cam


def far_plane(model: mujoco.MjModel) -> float:
    """Distance (m) of the far clipping plane, where depth reads when a pixel hits nothing."""
    return float(model.vis.map.zfar * model.stat.extent)


class CameraRig:
    """Renders the configured cameras of one model at one image size with a single shared renderer."""

    def __init__(
        self,
        model: mujoco.MjModel,
        cameras: tuple[str, ...],
        image_size: tuple[int, int],
        visible_groups: tuple[int, ...] = (0, 2),
        convex_hulls: bool = True,
    ):
        height, width = image_size
        if height <= 0 or width <= 0:
            raise ValueError(f"image_size must be positive (H, W), got {image_size}")
        self.model = model
        self.camera_ids = {name: camera_id(model, name) for name in cameras}
        self.image_size = (int(height), int(width))
        model.vis.quality.offsamples = 0
        self._renderer = mujoco.Renderer(model, int(height), int(width))
        self._option = mujoco.MjvOption()
        self._option.geomgroup[:] = [int(g in visible_groups) for g in range(len(self._option.geomgroup))]
        self._option.flags[mujoco.mjtVisFlag.mjVIS_CONVEXHULL] = int(convex_hulls)
        self._near = np.float32(model.vis.map.znear * model.stat.extent)
        self._far = np.float32(far_plane(model))

    def _update(self, data: mujoco.MjData, cam_id: int) -> None:
        self._renderer.update_scene(data, camera=cam_id, scene_option=self._option)
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0

    def render(
        self,
        data: mujoco.MjData,
        camera: str,
        *,
        rgb: bool = True,
        depth: bool = False,
        segmentation: bool = False,
    ) -> CameraFrame:
        """Render ``camera`` (a name) and return the requested images."""
        if camera not in self.camera_ids:
            raise ValueError(f"camera {camera!r} is not in this rig's cameras {list(self.camera_ids)}")
        frame = CameraFrame()
        if rgb or depth:
            self._update(data, self.camera_ids[camera])
            frame.rgb, frame.depth = self._render_rgbd(want_rgb=rgb, want_depth=depth)
        if segmentation:
            if not (rgb or depth):
                self._update(data, self.camera_ids[camera])
            self._renderer.enable_segmentation_rendering()
            try:
                seg = self._renderer.render()
                frame.segmentation = np.where(seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), seg[..., 0], -1)
            finally:
                self._renderer.disable_segmentation_rendering()
        return frame

    def render_view(self, data: mujoco.MjData, camera: str) -> np.ndarray:
        """A plain RGB image from any camera of the model (not only the rig's), for ``env.render()``."""
        self._update(data, camera_id(self.model, camera))
        return self._render_rgbd(want_rgb=True, want_depth=False)[0]

    def _render_rgbd(self, want_rgb: bool, want_depth: bool) -> tuple[np.ndarray | None, np.ndarray | None]:
        # mujoco.Renderer reads colour OR depth per render pass; reading both buffers after one mjr_render halves
        # the cost. The depth linearisation is Renderer.render's own (perspective cameras, mjDEPTH_ZEROFAR).
        r = self._renderer
        height, width = self.image_size
        rgb = np.empty((height, width, 3), dtype=np.uint8) if want_rgb else None
        depth = np.empty((height, width), dtype=np.float32) if want_depth else None
        if r._gl_context:
            r._gl_context.make_current()
        mujoco.mjr_render(r._rect, r.scene, r._mjr_context)
        mujoco.mjr_readPixels(rgb, depth, r._rect, r._mjr_context)
        if depth is not None:
            near, far = self._near, self._far
            c_coef = np.float32(-0.5) * (-(far + near) / (far - near)) - np.float32(0.5)
            d_coef = np.float32(-0.5) * (-(np.float32(2) * far * near) / (far - near))
            depth = (d_coef / (depth.astype(np.float64) + c_coef)).astype(np.float32)
        if r._gl_context:
            rgb = None if rgb is None else np.flipud(rgb)
            depth = None if depth is None else np.flipud(depth)
        return (None if rgb is None else np.ascontiguousarray(rgb)), (
            None if depth is None else np.ascontiguousarray(depth)
        )

    def close(self) -> None:
        """Free the renderer's GL resources (explicitly: EGL teardown at interpreter exit prints errors)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
