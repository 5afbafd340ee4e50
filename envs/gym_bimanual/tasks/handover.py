"""Handover (coordination): the left arm picks up a bar, hands it to the right arm, which places it on a target.

The bar (long axis along its x) spawns on the left half of the table, the target disc on the right half, both
randomised. Left and right grasps are held at the bar's two ends, so the arms must coordinate mid-air.

Stages: 1 the left arm holds the bar lifted, 2 both arms hold it, 3 handed over (only the right arm holds it,
lifted, left fingers clear), 4 (with ``place_on_target``) the bar rests on the target (centre within
``target_tolerance`` in xy, at table height, tilt under 15 degrees, left arm not touching). Success is the last
stage, held ``hold_steps`` control steps. Dropping the bar off the table fails.

Difficulty fields (:class:`HandoverDifficulty`):

| field | easy | medium | hard |
|---|---|---|---|
| ``place_on_target`` (adds stage 4) | False | True | True |
| ``bar_xy_range`` (m, half-range) | (0.03, 0.04) | (0.04, 0.06) | (0.05, 0.08) |
| ``bar_yaw_range_deg`` (half-range) | 5 | 15 | 25 |
| ``target_xy_range`` (m, half-range) | (0.02, 0.03) | (0.03, 0.05) | (0.04, 0.07) |
| ``target_tolerance`` (m) | 0.05 | 0.04 | 0.025 |
| ``hold_steps`` | 3 | 3 | 5 |
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import mujoco
import numpy as np

from gym_bimanual.base_env import LIFTED, PlacingDifficulty, PlacingEnv, TaskStatus
from gym_bimanual.geometry import tilt_deg

BAR_BODY = "bar"
BAR_HALF = (0.12, 0.015, 0.015)
"""Half sizes (m) of the bar."""
GRASP_OFFSET = 0.08
"""Distance (m) of each arm's grasp point from the bar centre along the bar's x axis (left at -, right at +)."""
BAR_CENTRE = (-0.2, 0.0)
"""Mean spawn position (m) of the bar centre."""
TARGET_CENTRE = (0.15, 0.0)
"""Mean position (m) of the target disc."""


@dataclass(frozen=True)
class HandoverDifficulty(PlacingDifficulty):
    """Randomisation ranges of Handover (stages, target tolerance and ``hold_steps`` from
    :class:`PlacingDifficulty`)."""

    bar_xy_range: tuple[float, float] = (0.03, 0.04)
    """Half-range (m) of the bar centre's x and y around ``BAR_CENTRE``."""
    bar_yaw_range_deg: float = 5.0
    """Half-range (degrees) of the bar's yaw."""
    target_xy_range: tuple[float, float] = (0.02, 0.03)
    """Half-range (m) of the target's x and y around ``TARGET_CENTRE``."""


class HandoverEnv(PlacingEnv):
    """Left arm picks the bar, hands it to the right arm, which (from medium on) places it on the target."""

    main_body = BAR_BODY
    task_description = "Pick up the bar with the left arm, hand it to the right arm and place it on the target."
    difficulty_presets: ClassVar[dict] = {
        "easy": HandoverDifficulty(),
        "medium": HandoverDifficulty(
            place_on_target=True, bar_xy_range=(0.04, 0.06), bar_yaw_range_deg=15.0, target_xy_range=(0.03, 0.05),
            target_tolerance=0.04, hold_steps=3,
        ),
        "hard": HandoverDifficulty(
            place_on_target=True, bar_xy_range=(0.05, 0.08), bar_yaw_range_deg=25.0, target_xy_range=(0.04, 0.07),
            target_tolerance=0.025, hold_steps=5,
        ),
    }

    def _add_objects(self, spec: mujoco.MjSpec) -> None:
        bar = self.add_free_body(spec, BAR_BODY)
        self.add_object_box(bar, "geom", BAR_HALF, mass=0.15, rgba=[0.85, 0.2, 0.2, 1])
        self.add_target_disc(spec)

    def _reset_objects(self, rng: np.random.Generator) -> None:
        d = self.difficulty
        self._spawn(rng, BAR_BODY, BAR_CENTRE, d.bar_xy_range, d.bar_yaw_range_deg, BAR_HALF[2])
        self._place_target(self._sample_xy(rng, TARGET_CENTRE, d.target_xy_range))
        self._bar_geoms = self._body_geoms(BAR_BODY)
        self._handed_over = False

    def privileged_state(self) -> dict[str, np.ndarray]:
        """``bar_pose`` (7: xyz + wxyz quaternion) and ``target_pos`` (3, on the table surface)."""
        return {"bar_pose": self.body_pose(BAR_BODY), "target_pos": self.target_pos()}

    def _evaluate(self) -> TaskStatus:
        pose = self.body_pose(BAR_BODY)
        height = pose[2] - BAR_HALF[2]
        left = self._arm_grasps("left", self._bar_geoms)
        right = self._arm_grasps("right", self._bar_geoms)
        left_touch = self._arm_touches("left", self._bar_geoms)
        lifted = height > LIFTED
        handed_over_now = right and lifted and not left_touch
        if handed_over_now:
            self._handed_over = True
        return self._placing_status(
            (left and right, 2, 0.5),
            (left and lifted, 1, 0.5 * float(right)),
            (True, 0, self._reach_progress(("left", pose[:3]))),
            reached_now=handed_over_now,
            reached=self._handed_over,
            position=pose,
            height=height,
            placeable=tilt_deg(pose[3:]) < 15.0 and not left_touch,
            failed=self._fell(BAR_BODY),
            extra={"handed_over": self._handed_over},
        )
