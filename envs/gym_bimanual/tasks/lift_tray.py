"""LiftTray (coordination): both arms grasp the two handles of a tray and lift it together, keeping it level.

The tray is a plate with an upright handle post at each end (left post toward the left arm). Its centre is
randomised in x/y and yaw. Success: the tray's centre is at least ``lift_height`` above its resting height and its
tilt (angle between the tray's z axis and world z) is at most ``max_tilt_deg``, for ``hold_steps`` consecutive
control steps. A one-arm lift tilts the tray and fails the tilt bound. Dropping the tray off the table fails.

Stages: 1 both handles grasped (both fingers of each arm touch its post), 2 tray lifted to half the height,
3 lifted to the full height while level.

Difficulty fields (:class:`LiftTrayDifficulty`):

| field | easy | medium | hard |
|---|---|---|---|
| ``xy_range`` (m, half-range of the centre) | (0.03, 0.04) | (0.05, 0.07) | (0.08, 0.10) |
| ``yaw_range_deg`` (half-range) | 5 | 15 | 25 |
| ``lift_height`` (m) | 0.08 | 0.12 | 0.15 |
| ``max_tilt_deg`` | 10 | 6 | 4 |
| ``hold_steps`` | 3 | 5 | 10 |
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import mujoco
import numpy as np

from gym_bimanual.base_env import BimanualEnv, Difficulty, TaskStatus
from gym_bimanual.geometry import tilt_deg

TRAY_BODY = "tray"
PLATE_HALF = (0.11, 0.08, 0.006)
"""Half sizes (m) of the tray plate."""
POST_HALF = (0.012, 0.015, 0.045)
"""Half sizes (m) of each handle post (x, y = grasp width, z)."""
POST_X = PLATE_HALF[0] + POST_HALF[0]
"""Offset (m) of each post from the tray centre along the tray's x axis (left post at -POST_X)."""
POST_GEOMS = {"left": "tray/left_post", "right": "tray/right_post"}


@dataclass(frozen=True)
class LiftTrayDifficulty(Difficulty):
    """Randomisation ranges and tolerances of LiftTray (``hold_steps`` from :class:`Difficulty`)."""

    xy_range: tuple[float, float] = (0.03, 0.04)
    """Half-range (m) of the tray centre's x and y around the table centre."""
    yaw_range_deg: float = 5.0
    """Half-range (degrees) of the tray's yaw."""
    lift_height: float = 0.08
    """Height (m) above the resting height the tray centre must reach."""
    max_tilt_deg: float = 10.0
    """Largest tilt (degrees) of the tray counted as level."""


class LiftTrayEnv(BimanualEnv):
    """Both arms lift a tray by its two handles and keep it level."""

    main_body = TRAY_BODY
    task_description = "Grasp both handles of the tray and lift it together, keeping it level."
    num_stages = 3
    difficulty_presets: ClassVar[dict] = {
        "easy": LiftTrayDifficulty(),
        "medium": LiftTrayDifficulty(
            xy_range=(0.05, 0.07), yaw_range_deg=15.0, lift_height=0.12, max_tilt_deg=6.0, hold_steps=5
        ),
        "hard": LiftTrayDifficulty(
            xy_range=(0.08, 0.10), yaw_range_deg=25.0, lift_height=0.15, max_tilt_deg=4.0, hold_steps=10
        ),
    }

    def _add_objects(self, spec: mujoco.MjSpec) -> None:
        tray = self.add_free_body(spec, TRAY_BODY)
        tray.add_geom(
            name="tray/plate", type=mujoco.mjtGeom.mjGEOM_BOX, size=PLATE_HALF, mass=0.25, rgba=[0.2, 0.5, 0.8, 1]
        )
        for arm, sign in (("left", -1.0), ("right", 1.0)):
            pos = [sign * POST_X, 0.0, POST_HALF[2] - PLATE_HALF[2]]
            self.add_object_box(tray, f"{arm}_post", POST_HALF, mass=0.05, rgba=[0.9, 0.6, 0.1, 1], pos=pos)

    def _reset_objects(self, rng: np.random.Generator) -> None:
        d = self.difficulty
        self._spawn(rng, TRAY_BODY, (0.0, 0.0), d.xy_range, d.yaw_range_deg, PLATE_HALF[2])
        self._post_geoms = {arm: {self.model.geom(g).id} for arm, g in POST_GEOMS.items()}

    def privileged_state(self) -> dict[str, np.ndarray]:
        """``tray_pose`` (7: xyz + wxyz quaternion) and the world positions of the two handle posts' centres."""
        pose = self.body_pose(TRAY_BODY)
        return {
            "tray_pose": pose,
            "left_handle": self.data.geom(POST_GEOMS["left"]).xpos.copy(),
            "right_handle": self.data.geom(POST_GEOMS["right"]).xpos.copy(),
        }

    def _evaluate(self) -> TaskStatus:
        d = self.difficulty
        pose = self.body_pose(TRAY_BODY)
        height = pose[2] - PLATE_HALF[2]
        tilt = tilt_deg(pose[3:])
        level = tilt <= d.max_tilt_deg
        grasped = all(self._arm_grasps(arm, self._post_geoms[arm]) for arm in ("left", "right"))
        half = 0.5 * d.lift_height
        handles = ((arm, self.data.geom(POST_GEOMS[arm]).xpos) for arm in ("left", "right"))
        return self._ladder_status(
            (grasped and height >= d.lift_height and level, 3, 0.0),
            (grasped and height >= half, 2, (height - half) / half),
            (grasped, 1, height / half),
            (True, 0, self._reach_progress(*handles)),
            failed=self._fell(TRAY_BODY),
            extra={"tray_height": float(height), "tray_tilt_deg": float(tilt)},
        )
