"""Scripted LiftTray expert: top-down grasp of both handle posts, then a synchronised vertical lift."""

from __future__ import annotations

import numpy as np

from gym_bimanual.geometry import pose, yaw_of
from gym_bimanual.scripted.core import Phase, top_down
from gym_bimanual.tasks.lift_tray import POST_HALF

LIFT = 0.18
"""Height (m) the handles are raised by (above every difficulty's ``lift_height``)."""


def lift_tray_phases(rng: np.random.Generator) -> list[Phase]:
    """Phases of one LiftTray demonstration (grasp depth and hover height randomised)."""
    depth = POST_HALF[2] * 0.6 + rng.uniform(-0.005, 0.005)
    hover = rng.uniform(0.06, 0.1)

    def grasp_goals(state, dz):
        closing_yaw = yaw_of(state["tray_pose"][3:]) + np.pi / 2
        return tuple(
            pose(top_down(arm, closing_yaw), state[f"{arm}_handle"] + [0.0, 0.0, POST_HALF[2] - depth + dz])
            for arm in ("left", "right")
        )

    grasp = {}

    def remember(state):
        grasp["goals"] = grasp_goals(state, 0.0)
        return grasp["goals"]

    def lifted(_state):
        return tuple(pose(g[:3, :3], g[:3, 3] + [0.0, 0.0, LIFT]) for g in grasp["goals"])

    return [
        Phase("approach", lambda s: grasp_goals(s, hover), grippers=(1.0, 1.0), speed=0.35, tol=0.015, max_steps=50),
        Phase("descend", remember, speed=0.15, tol=0.006, max_steps=30),
        Phase("grasp", lambda s: (None, None), grippers=(0.0, 0.0), min_steps=4, max_steps=10),
        Phase("lift", lifted, speed=0.1, tol=0.01, max_steps=50),
        Phase("hold", lambda s: (None, None), min_steps=200, max_steps=200),
    ]
