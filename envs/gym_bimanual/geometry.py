"""Small rigid-body helpers (quaternions are MuJoCo's ``[w, x, y, z]``)."""

from __future__ import annotations

import mujoco
import numpy as np


def quat_from_yaw(yaw: float) -> np.ndarray:
    """Quaternion of a rotation by ``yaw`` radians about world z."""
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def quat_to_mat(quat: np.ndarray) -> np.ndarray:
    """3x3 rotation matrix of a unit quaternion."""
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, np.asarray(quat, dtype=float))
    return mat.reshape(3, 3)


def yaw_of(quat: np.ndarray) -> float:
    """Heading (radians) of a body's x axis projected on the world xy plane."""
    x_axis = quat_to_mat(quat)[:, 0]
    return float(np.arctan2(x_axis[1], x_axis[0]))


def tilt_deg(quat: np.ndarray) -> float:
    """Angle (degrees) between a body's z axis and world z."""
    return float(np.degrees(np.arccos(np.clip(quat_to_mat(quat)[2, 2], -1.0, 1.0))))


def rot_z(yaw: float) -> np.ndarray:
    """3x3 rotation by ``yaw`` radians about z."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def pose(rotation: np.ndarray, position) -> np.ndarray:
    """4x4 homogeneous transform."""
    T = np.eye(4)
    T[:3, :3] = rotation
    T[:3, 3] = position
    return T
