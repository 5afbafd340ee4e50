"""PegInHole (precision): the left arm picks up and holds a square socket (a tube open at both ends), the right arm
picks up a square peg and inserts it into the socket mid-air.

Both lie along the world x axis at spawn: the socket on the left half of the table, the peg on the right half,
positions and yaws randomised. The socket's hole is ``clearance`` wider than the peg on each side.

Stages: 1 the left arm holds the socket lifted, 2 the right arm also holds the peg lifted, 3 the peg is aligned
at the opening (its tip within 3 cm of the opening plane, lateral offset under 1.5x the hole's half width, axes
within 10 degrees), 4 inserted: the peg tip is at least ``insert_depth`` inside the socket and within the hole's
cross-section (success, held ``hold_steps`` control steps). Merely touching the socket does not count.
``info["relative_pose_error"]`` is the distance (m) from the peg tip to the inserted region (on the socket
axis, at least ``insert_depth`` deep): 0 when inserted and centred. Dropping either object off the table fails.

Difficulty fields (:class:`PegInHoleDifficulty`):

| field | easy | medium | hard |
|---|---|---|---|
| ``clearance`` (m, per side) | 0.004 | 0.0025 | 0.0015 |
| ``insert_depth`` (m) | 0.025 | 0.035 | 0.045 |
| ``xy_range`` (m, half-range of both objects) | (0.02, 0.03) | (0.03, 0.05) | (0.04, 0.07) |
| ``yaw_range_deg`` (half-range) | 5 | 10 | 20 |
| ``hold_steps`` | 3 | 3 | 5 |
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import mujoco
import numpy as np

from gym_bimanual.base_env import LIFTED, BimanualEnv, Difficulty, TaskStatus, closeness

PEG_BODY, SOCKET_BODY = "peg", "socket"
PEG_HALF = (0.07, 0.011, 0.011)
"""Half sizes (m) of the peg (long axis x); its tip is the -x end."""
SOCKET_HALF_LENGTH = 0.04
"""Half length (m) of the socket tube along its x axis; the peg enters through the +x opening."""
WALL = 0.006
"""Socket wall thickness (m)."""
SOCKET_CENTRE, PEG_CENTRE = (-0.2, 0.0), (0.2, 0.0)
"""Mean spawn positions (m)."""


@dataclass(frozen=True)
class PegInHoleDifficulty(Difficulty):
    """Tolerances and randomisation ranges of PegInHole (``hold_steps`` from :class:`Difficulty`)."""

    clearance: float = 0.004
    """Gap (m) between the peg and the socket wall on each side."""
    insert_depth: float = 0.025
    """Depth (m) the peg tip must reach inside the socket."""
    xy_range: tuple[float, float] = (0.02, 0.03)
    """Half-range (m) of both objects' x and y around their mean spawn positions."""
    yaw_range_deg: float = 5.0
    """Half-range (degrees) of both objects' yaw."""


class PegInHoleEnv(BimanualEnv):
    """Left arm holds the socket, right arm inserts the peg."""

    main_body = PEG_BODY
    task_description = "Pick up the socket with the left arm and the peg with the right arm, and insert the peg."
    num_stages = 4
    difficulty_presets: ClassVar[dict] = {
        "easy": PegInHoleDifficulty(),
        "medium": PegInHoleDifficulty(
            clearance=0.0025, insert_depth=0.035, xy_range=(0.03, 0.05), yaw_range_deg=10.0, hold_steps=3
        ),
        "hard": PegInHoleDifficulty(
            clearance=0.0015, insert_depth=0.045, xy_range=(0.04, 0.07), yaw_range_deg=20.0, hold_steps=5
        ),
    }

    @property
    def hole_half(self) -> float:
        """Half width (m) of the socket's square hole."""
        return PEG_HALF[1] + self.difficulty.clearance

    def _add_objects(self, spec: mujoco.MjSpec) -> None:
        peg = self.add_free_body(spec, PEG_BODY)
        self.add_object_box(peg, "geom", PEG_HALF, mass=0.08, rgba=[0.9, 0.8, 0.1, 1])
        socket = self.add_free_body(spec, SOCKET_BODY)
        h, L = self.hole_half, SOCKET_HALF_LENGTH
        for name, size, pos in (
            ("top", (L, h + WALL, WALL / 2), (0, 0, h + WALL / 2)),
            ("bottom", (L, h + WALL, WALL / 2), (0, 0, -h - WALL / 2)),
            ("side_pos", (L, WALL / 2, h), (0, h + WALL / 2, 0)),
            ("side_neg", (L, WALL / 2, h), (0, -h - WALL / 2, 0)),
        ):
            self.add_object_box(socket, name, size, mass=0.04, rgba=[0.3, 0.3, 0.9, 1], pos=pos)

    def _reset_objects(self, rng: np.random.Generator) -> None:
        d = self.difficulty
        self._rest = {SOCKET_BODY: self.hole_half + WALL, PEG_BODY: PEG_HALF[2]}
        for body, centre in ((SOCKET_BODY, SOCKET_CENTRE), (PEG_BODY, PEG_CENTRE)):
            self._spawn(rng, body, centre, d.xy_range, d.yaw_range_deg, self._rest[body])
        self._geoms = {b: self._body_geoms(b) for b in (PEG_BODY, SOCKET_BODY)}

    def privileged_state(self) -> dict[str, np.ndarray]:
        """``peg_pose`` and ``socket_pose`` (7 each: xyz + wxyz quaternion; both long axes along body x, the peg
        tip at -x, the socket opening at +x), ``hole_half_width`` and ``insert_depth`` (m)."""
        return {
            "peg_pose": self.body_pose(PEG_BODY),
            "socket_pose": self.body_pose(SOCKET_BODY),
            "hole_half_width": np.array(self.hole_half),
            "insert_depth": np.array(self.difficulty.insert_depth),
        }

    def peg_tip_in_socket(self) -> tuple[np.ndarray, float]:
        """Peg tip position in the socket frame (x along the axis, 0 at the centre) and the axes' angle (deg)."""
        peg, socket = self.data.body(PEG_BODY), self.data.body(SOCKET_BODY)
        peg_R, socket_R = peg.xmat.reshape(3, 3), socket.xmat.reshape(3, 3)
        tip = peg.xpos - peg_R[:, 0] * PEG_HALF[0]
        local = socket_R.T @ (tip - socket.xpos)
        angle = float(np.degrees(np.arccos(np.clip(peg_R[:, 0] @ socket_R[:, 0], -1.0, 1.0))))
        return local, angle

    def _evaluate(self) -> TaskStatus:
        d = self.difficulty
        heights = {b: self.data.body(b).xpos[2] - self._rest[b] for b in (PEG_BODY, SOCKET_BODY)}
        socket_held = self._arm_grasps("left", self._geoms[SOCKET_BODY]) and heights[SOCKET_BODY] > LIFTED
        peg_held = self._arm_grasps("right", self._geoms[PEG_BODY]) and heights[PEG_BODY] > LIFTED
        local, angle = self.peg_tip_in_socket()
        depth = SOCKET_HALF_LENGTH - local[0]
        lateral = float(np.linalg.norm(local[1:]))
        goal_error = float(np.linalg.norm([max(0.0, d.insert_depth - depth), *local[1:]]))
        inside = depth >= d.insert_depth and np.all(np.abs(local[1:]) < self.hole_half) and angle < 10.0
        aligned = -0.03 < depth and lateral < 1.5 * self.hole_half and angle < 10.0
        return self._ladder_status(
            (socket_held and inside, 4, 0.0),
            (socket_held and peg_held and aligned, 3, np.clip(depth / d.insert_depth, 0.0, 1.0)),
            (socket_held and peg_held, 2, closeness(goal_error)),
            (socket_held, 1, float(self._arm_grasps("right", self._geoms[PEG_BODY])) * 0.5),
            (True, 0, self._reach_progress(("left", self.data.body(SOCKET_BODY).xpos))),
            failed=self._fell(PEG_BODY, SOCKET_BODY),
            extra={"relative_pose_error": goal_error, "insert_depth": float(depth)},
        )
