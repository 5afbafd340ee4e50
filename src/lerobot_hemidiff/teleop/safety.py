"""Start-up safety for leader-follower teleoperation: refuse a large leader/follower mismatch, then ramp.

When teleoperation starts, the follower jumps to wherever the leader is. `check_alignment` refuses to start when any
joint of the two differs by more than a bound (GELLO uses ~0.8 rad); `StartRamp` then blends the commanded
position from the follower's pose to the leader's over a few control steps.
"""

import numpy as np

DEFAULT_MAX_START_DELTA = 0.8
"""Largest leader/follower joint difference (rad) at which teleoperation may start (GELLO's bound)."""

DEFAULT_RAMP_STEPS = 10
"""Control steps over which the command blends from the follower's pose to the leader's."""


class LeaderFollowerMismatchError(RuntimeError):
    """The leader is too far from the follower to start teleoperation safely."""


def check_alignment(
    leader: dict[str, float], follower: dict[str, float], max_delta: float, ignore_suffix: str = "gripper.pos"
) -> None:
    """Raise `LeaderFollowerMismatchError` naming every joint whose leader and follower differ by > `max_delta`.

    Keys ending in `ignore_suffix` (the grippers, in [0, 1] rather than radians) are not compared. Every leader
    key must be present in `follower`.
    """
    missing = sorted(set(leader) - set(follower))
    if missing:
        raise KeyError(f"follower state lacks the leader's keys {missing}")
    far = {
        key: leader[key] - follower[key]
        for key in leader
        if not key.endswith(ignore_suffix) and abs(leader[key] - follower[key]) > max_delta
    }
    if far:
        details = ", ".join(f"{k} off by {d:+.2f} rad" for k, d in far.items())
        raise LeaderFollowerMismatchError(
            f"Leader and follower differ by more than {max_delta} rad: {details}. "
            "Move the leader to the follower's pose and start again."
        )


class StartRamp:
    """Blend from the follower's start pose to the leader's live pose over `steps` commands, then pass through."""

    def __init__(self, start: np.ndarray, steps: int):
        if steps < 1:
            raise ValueError(f"ramp steps must be >= 1, got {steps}")
        self.start = np.asarray(start, dtype=np.float64)
        self.steps = steps
        self._step = 0

    @property
    def done(self) -> bool:
        """Whether the ramp has reached the leader's pose."""
        return self._step >= self.steps

    def __call__(self, target: np.ndarray) -> np.ndarray:
        self._step = min(self._step + 1, self.steps)
        weight = self._step / self.steps
        return (1.0 - weight) * self.start + weight * np.asarray(target, dtype=np.float64)
