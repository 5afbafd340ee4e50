"""OccludedRetrieve (occlusion): a cube sits under a hood-shaped occluder; the left arm lifts the occluder away by
its handle, the right arm retrieves the cube.

The occluder is a roof with two side walls and a back wall on the left (-x) side, open toward the right arm, with
a handle post on its roof. At reset the cube is hidden from the ``top`` and ``left_wrist`` cameras (the roof and
the back wall block them) and visible only through the open side, e.g. from ``right_wrist``. Positions of the
occluder, the cube under it and the target disc are randomised.

Stages: 1 the left arm holds the occluder lifted, 2 the right arm grasps the cube, 3 the cube has been
retrieved: held by the right arm at least ``retrieve_height`` above the table (success without
``place_on_target``, judged on the current state), 4 (with ``place_on_target``) the retrieved cube rests on the
target, its centre within ``target_tolerance`` in xy.
Success is the last stage held ``hold_steps`` control steps. Dropping an object off the table fails.

Difficulty fields (:class:`OccludedRetrieveDifficulty`):

| field | easy | medium | hard |
|---|---|---|---|
| ``place_on_target`` (adds stage 4) | False | True | True |
| ``occluder_xy_range`` (m, half-range) | (0.02, 0.03) | (0.03, 0.05) | (0.04, 0.07) |
| ``occluder_yaw_range_deg`` (half-range) | 5 | 10 | 20 |
| ``cube_offset_range`` (m, half-range under the roof) | 0.01 | 0.02 | 0.03 |
| ``retrieve_height`` (m) | 0.08 | 0.1 | 0.12 |
| ``target_tolerance`` (m) | 0.05 | 0.04 | 0.025 |
| ``hold_steps`` | 3 | 3 | 5 |
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import mujoco
import numpy as np

from gym_bimanual.base_env import LIFTED, PlacingDifficulty, PlacingEnv, TaskStatus
from gym_bimanual.geometry import quat_from_yaw, quat_to_mat

CUBE_BODY, OCCLUDER_BODY = "cube", "occluder"
CUBE_HALF = 0.018
"""Half edge (m) of the cube."""
HOOD_HALF = (0.075, 0.07, 0.05)
"""Outer half sizes (m) of the occluder's hood (x, y, height)."""
HOOD_WALL = 0.005
"""Wall and roof thickness (m) of the hood."""
HANDLE_HALF = (0.012, 0.015, 0.03)
"""Half sizes (m) of the handle post on the roof."""
OCCLUDER_CENTRE = (-0.04, 0.0)
"""Mean spawn position (m) of the occluder (and the cube under it)."""
TARGET_CENTRE = (0.22, 0.08)
"""Mean position (m) of the target disc."""
TARGET_XY_RANGE = (0.03, 0.04)
"""Half-range (m) of the target's x and y around ``TARGET_CENTRE``."""


@dataclass(frozen=True)
class OccludedRetrieveDifficulty(PlacingDifficulty):
    """Randomisation ranges and retrieve height of OccludedRetrieve (stages, target tolerance and ``hold_steps``
    from :class:`PlacingDifficulty`)."""

    occluder_xy_range: tuple[float, float] = (0.02, 0.03)
    """Half-range (m) of the occluder's x and y around ``OCCLUDER_CENTRE``."""
    occluder_yaw_range_deg: float = 5.0
    """Half-range (degrees) of the occluder's yaw."""
    cube_offset_range: float = 0.01
    """Half-range (m) of the cube's x and y offset from the centre of the hood."""
    retrieve_height: float = 0.08
    """Height (m) of the cube's bottom above the table that counts as retrieved."""


class OccludedRetrieveEnv(PlacingEnv):
    """Left arm lifts the occluder away, right arm retrieves the hidden cube."""

    main_body = CUBE_BODY
    task_description = "Lift the occluder away with the left arm and retrieve the hidden cube with the right arm."
    difficulty_presets: ClassVar[dict] = {
        "easy": OccludedRetrieveDifficulty(),
        "medium": OccludedRetrieveDifficulty(
            place_on_target=True, occluder_xy_range=(0.03, 0.05), occluder_yaw_range_deg=10.0, cube_offset_range=0.02,
            retrieve_height=0.1, target_tolerance=0.04, hold_steps=3,
        ),
        "hard": OccludedRetrieveDifficulty(
            place_on_target=True, occluder_xy_range=(0.04, 0.07), occluder_yaw_range_deg=20.0, cube_offset_range=0.03,
            retrieve_height=0.12, target_tolerance=0.025, hold_steps=5,
        ),
    }

    def _add_objects(self, spec: mujoco.MjSpec) -> None:
        cube = self.add_free_body(spec, CUBE_BODY)
        self.add_object_box(cube, "geom", [CUBE_HALF] * 3, mass=0.05, rgba=[0.9, 0.1, 0.6, 1])
        hood = self.add_free_body(spec, OCCLUDER_BODY)
        hx, hy, hz, w = *HOOD_HALF, HOOD_WALL
        parts = (
            ("roof", (hx, hy, w), (0, 0, hz - w)),
            ("side_pos", (hx, w, hz - w), (0, hy - w, -w)),
            ("side_neg", (hx, w, hz - w), (0, -hy + w, -w)),
            ("back", (w, hy - 2 * w, hz - w), (-hx + w, 0, -w)),
            ("handle", HANDLE_HALF, (0, 0, hz + HANDLE_HALF[2])),
        )
        for name, size, pos in parts:
            rgba = [0.45, 0.45, 0.5, 1] if name != "handle" else [0.9, 0.6, 0.1, 1]
            self.add_object_box(hood, name, size, mass=0.04, rgba=rgba, pos=pos)
        self.add_target_disc(spec)

    def _reset_objects(self, rng: np.random.Generator) -> None:
        d = self.difficulty
        xy, yaw = self._spawn(
            rng, OCCLUDER_BODY, OCCLUDER_CENTRE, d.occluder_xy_range, d.occluder_yaw_range_deg, HOOD_HALF[2]
        )
        offset = quat_to_mat(quat_from_yaw(yaw))[:2, :2] @ (rng.uniform(-1, 1, 2) * d.cube_offset_range)
        cube_yaw = yaw + np.deg2rad(rng.uniform(-10.0, 10.0))
        self._place_free_body(CUBE_BODY, xy + offset, CUBE_HALF, cube_yaw)
        self._place_target(self._sample_xy(rng, TARGET_CENTRE, TARGET_XY_RANGE))
        self._geoms = {b: self._body_geoms(b) for b in (CUBE_BODY, OCCLUDER_BODY)}
        self._retrieved = False

    def privileged_state(self) -> dict[str, np.ndarray]:
        """``cube_pose``, ``occluder_pose`` (7 each: xyz + wxyz quaternion), the world position of the
        occluder's ``handle`` centre and ``target_pos`` (3, on the table surface)."""
        return {
            "cube_pose": self.body_pose(CUBE_BODY),
            "occluder_pose": self.body_pose(OCCLUDER_BODY),
            "handle": self.data.geom("occluder/handle").xpos.copy(),
            "target_pos": self.target_pos(),
        }

    def _evaluate(self) -> TaskStatus:
        d = self.difficulty
        cube = self.body_pose(CUBE_BODY)
        occluder_lifted = self.data.body(OCCLUDER_BODY).xpos[2] - HOOD_HALF[2] > LIFTED
        occluder_held = occluder_lifted and self._arm_grasps("left", self._geoms[OCCLUDER_BODY])
        cube_grasped = self._arm_grasps("right", self._geoms[CUBE_BODY])
        height = cube[2] - CUBE_HALF
        retrieved_now = cube_grasped and height >= d.retrieve_height
        self._retrieved |= retrieved_now
        return self._placing_status(
            (cube_grasped, 2, np.clip(height / d.retrieve_height, 0.0, 1.0)),
            (occluder_held, 1, self._reach_progress(("right", cube[:3]))),
            (True, 0, self._reach_progress(("left", self.data.geom("occluder/handle").xpos))),
            reached_now=retrieved_now,
            reached=self._retrieved,
            position=cube,
            height=height,
            failed=self._fell(CUBE_BODY, OCCLUDER_BODY),
            extra={"cube_height": float(height)},
        )
