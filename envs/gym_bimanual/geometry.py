"""Small rigid-body helpers (quaternions are MuJoCo's ``[w, x, y, z]``), on ``gymnasium_robotics.utils.rotations``;
also the one import of ``gymnasium_robotics.utils`` (``rotations``, ``mujoco_utils``) for the rest of the suite.

Importing ``gymnasium_robotics`` registers its environments and prints a Farama notice about its Adroit tasks to
stderr; :func:`_import_utils` imports it with that one notice left out (nothing else is hidden).
"""

from __future__ import annotations

import numpy as np


def _import_utils():
    try:
        from farama_notifications import notifications
    except ImportError:  # pragma: no cover - a dependency of gymnasium
        notifications = {}
    notice = notifications.pop("gymnasium_robotics", None)
    try:
        from gymnasium_robotics.utils import mujoco_utils, rotations
    finally:
        if notice is not None:
            notifications["gymnasium_robotics"] = notice
    return mujoco_utils, rotations


mujoco_utils, rotations = _import_utils()


def quat_from_yaw(yaw: float) -> np.ndarray:
    """Quaternion of a rotation by ``yaw`` radians about world z."""
    return rotations.euler2quat(np.array([0.0, 0.0, yaw]))


def quat_to_mat(quat: np.ndarray) -> np.ndarray:
    """3x3 rotation matrix of a unit quaternion."""
    return rotations.quat2mat(quat)


def yaw_of(quat: np.ndarray) -> float:
    """Heading (radians) of a body's x axis projected on the world xy plane."""
    x_axis = quat_to_mat(quat)[:, 0]
    return float(np.arctan2(x_axis[1], x_axis[0]))


def tilt_deg(quat: np.ndarray) -> float:
    """Angle (degrees) between a body's z axis and world z."""
    return float(np.degrees(np.arccos(np.clip(quat_to_mat(quat)[2, 2], -1.0, 1.0))))


def pose(rotation: np.ndarray, position) -> np.ndarray:
    """4x4 homogeneous transform."""
    T = np.eye(4)
    T[:3, :3] = rotation
    T[:3, 3] = position
    return T
