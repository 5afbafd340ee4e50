"""Scripted PegInHole expert: both arms pick their object top-down (tilted away from each other), present them
mid-air with the socket axis along world x, then the right arm aligns the peg tip with the socket opening and
pushes it in along the socket axis, re-aiming at every step from the measured object and TCP poses."""

from __future__ import annotations

import numpy as np

from gym_bimanual.geometry import pose, quat_to_mat, yaw_of
from gym_bimanual.scripted.core import Phase, top_down
from gym_bimanual.tasks.peg_in_hole import PEG_HALF, SOCKET_HALF_LENGTH

SOCKET_GRASP, PEG_GRASP = -0.02, 0.04
"""Grasp points (m) along each object's x axis from its centre."""


def _as_matrix(body_pose: np.ndarray) -> np.ndarray:
    return pose(quat_to_mat(body_pose[3:]), body_pose[:3])


def _grasp(body_pose: np.ndarray, arm: str, offset: float, dz: float, tilt: float) -> np.ndarray:
    R = quat_to_mat(body_pose[3:])
    point = body_pose[:3] + R[:, 0] * offset + [0.0, 0.0, dz]
    return pose(top_down(arm, yaw_of(body_pose[3:]) + np.pi / 2, tilt), point)


def _carry(body_pose: np.ndarray, tcp: np.ndarray, desired: np.ndarray) -> np.ndarray:
    """TCP goal that moves a held object from ``body_pose`` to the 4x4 ``desired`` pose."""
    return desired @ np.linalg.inv(_as_matrix(body_pose)) @ tcp


def peg_in_hole_phases(rng: np.random.Generator) -> list[Phase]:
    """Phases of one PegInHole demonstration (presentation point, tilts and hover randomised)."""
    hover = rng.uniform(0.06, 0.09)
    tilt = np.deg2rad(rng.uniform(20.0, 30.0))
    present = np.array([rng.uniform(-0.09, -0.05), rng.uniform(-0.03, 0.03), rng.uniform(0.17, 0.21)])

    def pick(dz):
        return lambda s: (
            _grasp(s["socket_pose"], "left", SOCKET_GRASP, dz, tilt),
            _grasp(s["peg_pose"], "right", PEG_GRASP, dz, tilt),
        )

    def lift(s):
        up = np.array([0.0, 0.0, 0.1])
        return pose(s["left_tcp"][:3, :3], s["left_tcp"][:3, 3] + up), pose(
            s["right_tcp"][:3, :3], s["right_tcp"][:3, 3] + up
        )

    def peg_goal(s, socket: np.ndarray, standoff: float) -> np.ndarray:
        """Right TCP goal putting the peg tip ``standoff`` outside the opening of ``socket`` (4x4), on its axis."""
        tip_to_centre = PEG_HALF[0] + SOCKET_HALF_LENGTH + standoff
        desired = socket @ pose(np.eye(3), [tip_to_centre, 0.0, 0.0])
        return _carry(s["peg_pose"], s["right_tcp"], desired)

    def present_goals(s):
        socket = pose(np.eye(3), present)
        return _carry(s["socket_pose"], s["left_tcp"], socket), peg_goal(s, socket, 0.06)

    def insert(standoff):
        return lambda s: (None, peg_goal(s, _as_matrix(s["socket_pose"]), standoff))

    def inserted(s):
        socket = _as_matrix(s["socket_pose"])
        peg = _as_matrix(s["peg_pose"])
        tip = peg[:3, 3] - peg[:3, 0] * PEG_HALF[0]
        local = np.linalg.inv(socket) @ np.append(tip, 1.0)
        return SOCKET_HALF_LENGTH - local[0] >= float(s["insert_depth"]) + 0.004

    return [
        Phase("approach", pick(hover), grippers=(1.0, 1.0), speed=0.35, tol=0.015),
        Phase("descend", pick(0.002), speed=0.15, tol=0.006, max_steps=30),
        Phase("close", lambda s: (None, None), grippers=(0.0, 0.0), min_steps=4, max_steps=10),
        Phase("lift", lift, speed=0.2, tol=0.02, max_steps=30),
        Phase("present", present_goals, speed=0.2, tol=0.01, max_steps=50),
        Phase("align", insert(0.015), speed=0.05, tol=0.003, track=True, min_steps=5, max_steps=40),
        Phase("insert", insert(-0.06), speed=0.04, done=inserted, track=True, max_steps=60),
        Phase("hold", lambda s: (None, None), min_steps=100, max_steps=100),
    ]
