"""Scripted Handover expert: left top-down pick at the bar's left end, carry to a mid-air handover point, right
top-down grasp at the bar's right end, left release and retreat, right place on the target and release."""

from __future__ import annotations

import numpy as np

from gym_bimanual.geometry import pose, quat_to_mat, yaw_of
from gym_bimanual.scripted.core import Phase, top_down
from gym_bimanual.tasks.handover import BAR_HALF, GRASP_OFFSET


def _grasp_point(bar_pose: np.ndarray, sign: float, dz: float) -> np.ndarray:
    return bar_pose[:3] + quat_to_mat(bar_pose[3:])[:, 0] * (sign * GRASP_OFFSET) + [0.0, 0.0, dz]


def handover_phases(rng: np.random.Generator) -> list[Phase]:
    """Phases of one Handover demonstration (handover point, hover heights and grasp depth randomised)."""
    hover = rng.uniform(0.06, 0.09)
    depth = rng.uniform(0.0, 0.004)
    meet = np.array([rng.uniform(-0.03, 0.03), rng.uniform(-0.03, 0.03), rng.uniform(0.18, 0.22)])
    tilt = np.deg2rad(rng.uniform(20.0, 30.0))

    def bar_grasp(arm, dz):
        sign = -1.0 if arm == "left" else 1.0

        def goals(state):
            bar = state["bar_pose"]
            goal = pose(top_down(arm, yaw_of(bar[3:]) + np.pi / 2, tilt), _grasp_point(bar, sign, dz + depth))
            return (goal, None) if arm == "left" else (None, goal)

        return goals

    def carry(_state):
        return pose(top_down("left", np.pi / 2, tilt), meet + [-GRASP_OFFSET, 0.0, 0.0]), None

    def left_retreat(state):
        return pose(top_down("left", np.pi / 2), [-0.25, 0.0, 0.25]), None

    def over_target(dz):
        def goals(state):
            bar = state["bar_pose"]
            offset = quat_to_mat(bar[3:])[:, 0] * GRASP_OFFSET
            place = state["target_pos"] + offset + [0.0, 0.0, BAR_HALF[2] + dz]
            return None, pose(top_down("right", yaw_of(bar[3:]) + np.pi / 2, tilt), place)

        return goals

    def right_up(state):
        bar = state["bar_pose"]
        return None, pose(top_down("right", yaw_of(bar[3:]) + np.pi / 2, tilt), _grasp_point(bar, 1.0, 0.12))

    return [
        Phase("left_approach", bar_grasp("left", hover), grippers=(1.0, 1.0), speed=0.35, tol=0.015),
        Phase("left_descend", bar_grasp("left", 0.0), speed=0.15, tol=0.006, max_steps=30),
        Phase("left_close", lambda s: (None, None), grippers=(0.0, None), min_steps=4, max_steps=10),
        Phase("carry", carry, speed=0.2, tol=0.015),
        Phase("right_approach", bar_grasp("right", hover), speed=0.3, tol=0.015),
        Phase("right_descend", bar_grasp("right", 0.0), speed=0.12, tol=0.006, max_steps=30),
        Phase("right_close", lambda s: (None, None), grippers=(None, 0.0), min_steps=4, max_steps=10),
        Phase("left_open", lambda s: (None, None), grippers=(1.0, None), min_steps=4, max_steps=10),
        Phase("left_retreat", left_retreat, speed=0.25, tol=0.03, max_steps=30),
        Phase("over_target", over_target(0.08), speed=0.25, tol=0.015),
        Phase("lower", over_target(0.004), speed=0.12, tol=0.006, max_steps=30),
        Phase("release", lambda s: (None, None), grippers=(None, 1.0), min_steps=4, max_steps=10),
        Phase("right_retreat", right_up, speed=0.2, tol=0.02, min_steps=100, max_steps=100),
    ]
