"""GELLO joint calibration: raw Dynamixel ticks <-> ALOHA joint angles, fitted from known poses.

A GELLO joint reads `q = (ticks / 2048 * pi - offset) * sign`. The offset is a multiple of pi/2 (the servo horn can
be mounted in four ways; GELLO's own `gello_get_offset.py` searches these), found by putting the leader in a known
pose. The sign is found from a second known pose (the direction each joint moved). The gripper trigger is mapped
linearly from its closed reading (0) to its open reading (1) and clipped.

The result is stored in LeRobot's teleoperator calibration file (`dict[str, MotorCalibration]`, JSON) with this
encoding, since GELLO's calibration lives in software and is never written to the servos:
  - joint:   `homing_offset` = offset in ticks (a multiple of 1024), `drive_mode` = 0 for sign +1 and 1 for sign -1,
             `range_min`/`range_max` = 0/4095 (unused);
  - gripper: `homing_offset` = closed reading in ticks, `range_min`/`range_max` = the sorted closed/open readings,
             `drive_mode` = 0 when open > closed, 1 otherwise.
"""

from dataclasses import dataclass

import numpy as np
from lerobot.motors import MotorCalibration

TICKS_PER_REV = 4096
"""Encoder resolution of an XL330 servo."""

OFFSET_STEP = np.pi / 2
"""Offsets are searched in multiples of this angle."""


def ticks_to_radians(ticks: np.ndarray) -> np.ndarray:
    """Raw multi-turn ticks to the servo's shaft angle in radians (`ticks / 2048 * pi`)."""
    return np.asarray(ticks, dtype=np.float64) * (2 * np.pi / TICKS_PER_REV)


def radians_to_ticks(angle: np.ndarray) -> np.ndarray:
    """Shaft angle in radians to the nearest integer tick (the encoder's quantisation)."""
    return np.rint(np.asarray(angle, dtype=np.float64) * (TICKS_PER_REV / (2 * np.pi))).astype(np.int64)


def fit_signs(
    ticks_a: np.ndarray,
    ticks_b: np.ndarray,
    pose_a: np.ndarray,
    pose_b: np.ndarray,
    names: list[str],
    tolerance: float = 0.35,
) -> np.ndarray:
    """Each joint's sign (+1/-1) from the motion between two known poses.

    Raises `ValueError` naming every joint whose measured motion does not match the expected one in magnitude
    (within `tolerance` radians) or that the two poses do not move.
    """
    expected = np.asarray(pose_b, dtype=np.float64) - np.asarray(pose_a, dtype=np.float64)
    measured = ticks_to_radians(np.asarray(ticks_b) - np.asarray(ticks_a))
    still = [n for n, d in zip(names, expected, strict=True) if abs(d) <= tolerance]
    if still:
        raise ValueError(
            f"The two calibration poses must move every joint by more than {tolerance} rad; they do not move {still}."
        )
    wrong = [
        f"{n} (expected {abs(e):.2f} rad, measured {abs(m):.2f} rad)"
        for n, e, m in zip(names, expected, measured, strict=True)
        if abs(abs(m) - abs(e)) > tolerance
    ]
    if wrong:
        raise ValueError(f"Leader was not in the calibration poses; joint motion mismatch: {', '.join(wrong)}.")
    return np.sign(expected * measured)


def fit_offsets(
    ticks: np.ndarray, pose: np.ndarray, signs: np.ndarray, names: list[str], tolerance: float = 0.35
) -> np.ndarray:
    """Each joint's offset, the multiple of pi/2 that best maps `ticks` to the known `pose` given `signs`.

    This is GELLO's search over candidate offsets `k * pi/2`, solved in closed form. Raises `ValueError` naming
    every joint whose best fit is still further than `tolerance` radians from the pose.
    """
    raw = ticks_to_radians(ticks)
    pose = np.asarray(pose, dtype=np.float64)
    offsets = np.rint((raw - signs * pose) / OFFSET_STEP) * OFFSET_STEP
    residual = np.abs((raw - offsets) * signs - pose)
    far = [f"{n} ({r:.2f} rad)" for n, r in zip(names, residual, strict=True) if r > tolerance]
    if far:
        raise ValueError(f"Leader was not in the calibration pose; these joints are too far from it: {', '.join(far)}.")
    return offsets


def gripper_fraction(ticks: np.ndarray | float, closed_ticks: float, open_ticks: float) -> np.ndarray:
    """Gripper reading mapped linearly to [0 (closed), 1 (open)] and clipped."""
    return np.clip((np.asarray(ticks, dtype=np.float64) - closed_ticks) / (open_ticks - closed_ticks), 0.0, 1.0)


@dataclass
class GelloCalibration:
    """One GELLO arm's software calibration: per-joint offsets and signs, gripper closed/open readings."""

    offsets: np.ndarray
    """(J,) joint offsets in radians, multiples of pi/2."""
    signs: np.ndarray
    """(J,) joint signs, +1 or -1."""
    gripper_closed_ticks: int
    """Raw gripper reading with the trigger squeezed shut."""
    gripper_open_ticks: int
    """Raw gripper reading with the trigger released."""

    min_gripper_travel_ticks = 50
    """Fewer ticks between closed and open readings means the trigger was not moved during calibration."""

    def __post_init__(self) -> None:
        self.offsets = np.asarray(self.offsets, dtype=np.float64)
        self.signs = np.asarray(self.signs, dtype=np.float64)
        if self.offsets.shape != self.signs.shape or self.offsets.ndim != 1:
            raise ValueError(f"offsets {self.offsets.shape} and signs {self.signs.shape} must be equal-length vectors")
        if not np.all(np.abs(self.signs) == 1):
            raise ValueError(f"signs must be +1 or -1, got {self.signs.tolist()}")
        travel = abs(self.gripper_open_ticks - self.gripper_closed_ticks)
        if travel < self.min_gripper_travel_ticks:
            raise ValueError(
                f"gripper open ({self.gripper_open_ticks}) and closed ({self.gripper_closed_ticks}) readings differ by "
                f"{travel} ticks (< {self.min_gripper_travel_ticks}): squeeze and release the trigger when asked"
            )

    @classmethod
    def fit(
        cls,
        ticks_a: np.ndarray,
        ticks_b: np.ndarray,
        pose_a: np.ndarray,
        pose_b: np.ndarray,
        joint_names: list[str],
        tolerance: float = 0.35,
    ) -> "GelloCalibration":
        """Calibrate from two readings of all J+1 servos: pose A with the trigger open, pose B with it closed."""
        ticks_a, ticks_b = np.asarray(ticks_a), np.asarray(ticks_b)
        n = len(joint_names)
        if ticks_a.shape != (n + 1,) or ticks_b.shape != (n + 1,):
            raise ValueError(f"expected {n + 1} readings (joints + gripper), got {ticks_a.shape} and {ticks_b.shape}")
        signs = fit_signs(ticks_a[:n], ticks_b[:n], pose_a, pose_b, joint_names, tolerance)
        offsets = fit_offsets(ticks_a[:n], pose_a, signs, joint_names, tolerance)
        return cls(offsets, signs, int(ticks_b[n]), int(ticks_a[n]))

    def positions(self, ticks: np.ndarray) -> np.ndarray:
        """(J+1,) raw readings -> J joint angles in radians followed by the gripper fraction in [0, 1]."""
        ticks = np.asarray(ticks)
        n = len(self.offsets)
        joints = (ticks_to_radians(ticks[:n]) - self.offsets) * self.signs
        grip = gripper_fraction(ticks[n], self.gripper_closed_ticks, self.gripper_open_ticks)
        return np.append(joints, grip)

    def ticks(self, positions: np.ndarray) -> np.ndarray:
        """Inverse of `positions`: what the servos read when the arm is at `positions` (quantised to ticks)."""
        positions = np.asarray(positions, dtype=np.float64)
        n = len(self.offsets)
        joints = radians_to_ticks(positions[:n] * self.signs + self.offsets)
        grip = np.rint(
            self.gripper_closed_ticks + positions[n] * (self.gripper_open_ticks - self.gripper_closed_ticks)
        )
        return np.append(joints, int(grip)).astype(np.int64)

    def to_motor_calibration(self, names: list[str], ids: list[int]) -> dict[str, MotorCalibration]:
        """Encode as LeRobot calibration entries (joints then gripper, in `names` order)."""
        if len(names) != len(self.offsets) + 1 or len(ids) != len(names):
            raise ValueError(f"need {len(self.offsets) + 1} names and ids, got {len(names)} and {len(ids)}")
        out = {
            name: MotorCalibration(
                id=int(motor_id),
                drive_mode=0 if sign > 0 else 1,
                homing_offset=int(radians_to_ticks(offset)),
                range_min=0,
                range_max=TICKS_PER_REV - 1,
            )
            for name, motor_id, offset, sign in zip(names[:-1], ids[:-1], self.offsets, self.signs, strict=True)
        }
        closed, opened = self.gripper_closed_ticks, self.gripper_open_ticks
        out[names[-1]] = MotorCalibration(
            id=int(ids[-1]),
            drive_mode=0 if opened > closed else 1,
            homing_offset=closed,
            range_min=min(closed, opened),
            range_max=max(closed, opened),
        )
        return out

    @classmethod
    def from_motor_calibration(cls, calibration: dict[str, MotorCalibration], names: list[str]) -> "GelloCalibration":
        """Decode LeRobot calibration entries written by `to_motor_calibration`."""
        missing = [n for n in names if n not in calibration]
        if missing:
            raise ValueError(f"calibration has no entry for {missing}")
        joints = [calibration[n] for n in names[:-1]]
        grip = calibration[names[-1]]
        opened = grip.range_max if grip.drive_mode == 0 else grip.range_min
        return cls(
            offsets=ticks_to_radians([c.homing_offset for c in joints]),
            signs=[1.0 if c.drive_mode == 0 else -1.0 for c in joints],
            gripper_closed_ticks=grip.homing_offset,
            gripper_open_ticks=opened,
        )
