"""Scripted OccludedRetrieve expert: the left arm grasps the occluder's handle top-down, lifts it and carries it
aside; then the right arm picks the cube top-down, lifts it and (when the task asks) places it on the target."""

from __future__ import annotations

import numpy as np

from gym_bimanual.geometry import pose, yaw_of
from gym_bimanual.scripted.core import Phase, top_down
from gym_bimanual.tasks.occluded_retrieve import CUBE_HALF, HANDLE_HALF


def _cube_closing_yaw(cube_yaw: float) -> float:
    """Closing direction along one of the cube's horizontal face normals, the one nearest world y."""
    candidates = cube_yaw + np.pi / 2 * np.arange(4)
    return float(candidates[np.argmax(np.abs(np.sin(candidates)))])


def occluded_retrieve_phases(rng: np.random.Generator) -> list[Phase]:
    """Phases of one OccludedRetrieve demonstration (hover, aside point and lift height randomised)."""
    hover = rng.uniform(0.06, 0.09)
    aside = np.array([rng.uniform(-0.28, -0.24), rng.uniform(0.0, 0.08), rng.uniform(0.26, 0.3)])
    depth = HANDLE_HALF[2] * 0.6 + rng.uniform(-0.004, 0.004)

    def handle(dz):
        def goals(s):
            closing = yaw_of(s["occluder_pose"][3:]) + np.pi / 2
            return pose(top_down("left", closing), s["handle"] + [0.0, 0.0, HANDLE_HALF[2] - depth + dz]), None

        return goals

    def left_up(s):
        return pose(s["left_tcp"][:3, :3], s["left_tcp"][:3, 3] + [0.0, 0.0, 0.17]), None

    def left_aside(s):
        return pose(s["left_tcp"][:3, :3], aside), None

    def cube(dz):
        def goals(s):
            closing = _cube_closing_yaw(yaw_of(s["cube_pose"][3:]))
            return None, pose(top_down("right", closing), s["cube_pose"][:3] + [0.0, 0.0, 0.003 + dz])

        return goals

    def right_up(s):
        return None, pose(s["right_tcp"][:3, :3], s["right_tcp"][:3, 3] + [0.0, 0.0, 0.16])

    def over_target(dz):
        return lambda s: (None, pose(s["right_tcp"][:3, :3], s["target_pos"] + [0.0, 0.0, CUBE_HALF + 0.003 + dz]))

    return [
        Phase("left_approach", handle(hover), grippers=(1.0, 1.0), speed=0.35, tol=0.015),
        Phase("left_descend", handle(0.0), speed=0.15, tol=0.006, max_steps=30),
        Phase("left_close", lambda s: (None, None), grippers=(0.0, None), min_steps=4, max_steps=10),
        Phase("left_lift", left_up, speed=0.2, tol=0.015, max_steps=30),
        Phase("left_aside", left_aside, speed=0.25, tol=0.02, max_steps=40),
        Phase("right_approach", cube(hover), speed=0.35, tol=0.015),
        Phase("right_descend", cube(0.0), speed=0.15, tol=0.006, max_steps=30),
        Phase("right_close", lambda s: (None, None), grippers=(None, 0.0), min_steps=4, max_steps=10),
        Phase("right_lift", right_up, speed=0.2, tol=0.015, max_steps=30),
        Phase("over_target", over_target(0.1), speed=0.25, tol=0.015),
        Phase("lower", over_target(0.0), speed=0.12, tol=0.006, max_steps=30),
        Phase("release", lambda s: (None, None), grippers=(None, 1.0), min_steps=100, max_steps=100),
    ]
