"""Depth images -> a fixed-size world-frame point cloud (the DP3 / HemiDiff recipe).

1. Back-project every pixel of every camera (pinhole model from MuJoCo's ``fovy``, principal point at the image
   centre, pixel centres at ``u + 0.5``; MuJoCo cameras look along -z with +y up) and move it to the world frame
   with ``cam_xmat`` / ``cam_xpos``.
2. Drop pixels at the far plane (nothing was hit) and pixels a caller excludes (e.g. an occlusion patch), then
   crop to the workspace box.
3. Farthest-point sampling to ``num_points``. Exact FPS over all ~30k fused pixels costs O(N * M); the candidates
   are first thinned on a voxel grid (one point per occupied voxel, the voxel edge grown until at most
   ``FPS_CANDIDATES_PER_POINT * num_points`` voxels are occupied): this evens out the density differences between
   near and far surfaces and never drops an isolated point's region, and FPS then runs exactly on the survivors.
   The first sample is the candidate farthest from the candidates' centroid, so the result is deterministic.
   With fewer candidates than ``num_points`` every candidate is kept and the list is padded by repeating them;
   with none at all the cloud is all zeros.
"""

from __future__ import annotations

import mujoco
import numpy as np

FPS_CANDIDATES_PER_POINT = 8
"""Candidates kept per output point before farthest-point sampling (a speed / coverage trade-off)."""


OPENGL_TO_OPENCV = np.diag([1.0, -1.0, -1.0])
"""Axis flip between MuJoCo's camera frame (looking along -z, +y up) and OpenCV's (along +z, +y down)."""


def camera_intrinsics(model: mujoco.MjModel, cam_id: int, image_size: tuple[int, int]) -> np.ndarray:
    """OpenCV pinhole matrix K (3, 3) of camera ``cam_id`` at ``image_size`` (H, W): square pixels, focal from
    ``fovy``, principal point at the image centre, pixel (u, v) centred at integer coordinates (as RealSense's)."""
    height, width = image_size
    focal = 0.5 * height / np.tan(np.deg2rad(model.cam_fovy[cam_id]) / 2)
    return np.array([[focal, 0.0, width / 2 - 0.5], [0.0, focal, height / 2 - 0.5], [0.0, 0.0, 1.0]])


def camera_extrinsics(data: mujoco.MjData, cam_id: int) -> np.ndarray:
    """World-from-camera pose (4, 4) of camera ``cam_id`` in OpenCV axes (x right, y down, z forward)."""
    pose = np.eye(4)
    pose[:3, :3] = data.cam_xmat[cam_id].reshape(3, 3) @ OPENGL_TO_OPENCV
    pose[:3, 3] = data.cam_xpos[cam_id]
    return pose


def camera_points(model: mujoco.MjModel, data: mujoco.MjData, cam_id: int, depth: np.ndarray) -> np.ndarray:
    """World-frame xyz (H*W, 3) of every pixel of a depth image from camera ``cam_id`` (row-major order)."""
    height, width = depth.shape
    focal = camera_intrinsics(model, cam_id, depth.shape)[0, 0]
    u = (np.arange(width) + 0.5 - width / 2) / focal
    v = (np.arange(height) + 0.5 - height / 2) / focal
    d = depth.astype(np.float64)
    local = np.stack([u[None, :] * d, -v[:, None] * d, -d], axis=-1).reshape(-1, 3)
    rotation = data.cam_xmat[cam_id].reshape(3, 3)
    return local @ rotation.T + data.cam_xpos[cam_id]


def valid_pixels(depth: np.ndarray, far: float, excluded: np.ndarray | None = None) -> np.ndarray:
    """Boolean (H*W,) mask of pixels that hit something and are not ``excluded`` (a bool (H, W) mask)."""
    keep = depth.reshape(-1) < far * (1 - 1e-4)
    if excluded is not None:
        if excluded.shape != depth.shape:
            raise ValueError(f"excluded-pixel mask has shape {excluded.shape}, expected the image's {depth.shape}")
        keep &= ~excluded.reshape(-1)
    return keep


def in_box(xyz: np.ndarray, box: tuple[tuple[float, float, float], tuple[float, float, float]]) -> np.ndarray:
    """Boolean mask of points inside the axis-aligned box ``(min xyz, max xyz)`` (bounds included)."""
    low, high = np.asarray(box[0]), np.asarray(box[1])
    return np.all((xyz >= low) & (xyz <= high), axis=1)


def voxel_thin(xyz: np.ndarray, limit: int) -> np.ndarray:
    """Sorted indices of one point per occupied voxel (a deterministic pick), at most ``limit`` of them.

    The voxel edge starts at ``1.2 * sqrt(area / limit)`` (``area``: the product of the two largest extents, as for
    points on surfaces, with a margin for what is not flat) and grows until no more than ``limit`` voxels are
    occupied (a stride thins any excess left after four rounds)."""
    if len(xyz) <= limit:
        return np.arange(len(xyz))
    origin = xyz.min(axis=0)
    extent = np.sort(np.ptp(xyz, axis=0))[::-1]
    size = max(1.2 * float(np.sqrt(extent[0] * extent[1] / limit)), 1e-4)
    offsets = xyz - origin  # >= 0, so truncation is floor
    for _ in range(4):
        keys = (offsets * (1.0 / size)).astype(np.int64)
        dims = keys.max(axis=0) + 1
        flat = (keys[:, 0] * dims[1] + keys[:, 1]) * dims[2] + keys[:, 2]
        order = np.argsort(flat)
        ordered = flat[order]
        new_voxel = np.empty(len(ordered), dtype=bool)
        new_voxel[0] = True
        np.not_equal(ordered[1:], ordered[:-1], out=new_voxel[1:])
        first = np.sort(order[new_voxel])
        if len(first) <= limit:
            return first
        size *= 1.1 * np.sqrt(len(first) / limit)
    return first[np.linspace(0, len(first) - 1, limit).astype(np.int64)]


def farthest_point_sample(xyz: np.ndarray, num_points: int) -> np.ndarray:
    """Indices (num_points,) into ``xyz`` (M, 3) chosen by voxel-thinned farthest-point sampling (module doc)."""
    count = len(xyz)
    if num_points <= 0:
        raise ValueError(f"num_points must be positive, got {num_points}")
    if count == 0:
        raise ValueError("cannot sample from an empty point set")
    candidates = voxel_thin(xyz, FPS_CANDIDATES_PER_POINT * num_points)
    pts = xyz[candidates].astype(np.float32)
    if len(pts) <= num_points:
        return candidates[np.resize(np.arange(len(pts)), num_points)]
    x, y, z = (np.ascontiguousarray(pts[:, i]) for i in range(3))
    nearest = np.full(len(pts), np.inf, dtype=np.float32)
    scratch = np.empty_like(nearest)
    delta = np.empty_like(nearest)
    chosen = np.empty(num_points, dtype=np.int64)
    current = int(np.argmax(((pts - pts.mean(axis=0)) ** 2).sum(axis=1)))
    for i in range(num_points):
        chosen[i] = current
        np.subtract(x, x[current], out=delta)
        np.multiply(delta, delta, out=scratch)
        np.subtract(y, y[current], out=delta)
        scratch += delta * delta
        np.subtract(z, z[current], out=delta)
        scratch += delta * delta
        np.minimum(nearest, scratch, out=nearest)
        current = int(np.argmax(nearest))
    return candidates[chosen]
