import numpy as np
import pytest

from lerobot_hemidiff.teleop.safety import (
    LeaderFollowerMismatchError,
    StartRamp,
    check_alignment,
)
from lerobot_hemidiff.teleop.smoothing import ExponentialSmoother


def test_alignment_refuses_a_large_mismatch_and_names_the_joint():
    leader = {"left_waist.pos": 0.0, "left_elbow.pos": 1.5, "left_gripper.pos": 1.0}
    follower = {"left_waist.pos": 0.1, "left_elbow.pos": 0.2, "left_gripper.pos": 0.0}
    with pytest.raises(LeaderFollowerMismatchError, match=r"left_elbow.pos off by \+1.30 rad") as err:
        check_alignment(leader, follower, max_delta=0.8)
    assert "left_waist" not in str(err.value) and "gripper" not in str(err.value)


def test_alignment_accepts_small_differences_and_ignores_grippers():
    check_alignment({"a.pos": 0.5, "gripper.pos": 1.0}, {"a.pos": 0.0, "gripper.pos": 0.0}, max_delta=0.8)


def test_alignment_needs_every_leader_key():
    with pytest.raises(KeyError, match="b.pos"):
        check_alignment({"a.pos": 0.0, "b.pos": 0.0}, {"a.pos": 0.0}, max_delta=0.8)


def test_ramp_blends_from_follower_to_leader_then_passes_through():
    ramp = StartRamp(np.zeros(2), steps=4)
    outs = [ramp(np.array([1.0, -2.0])) for _ in range(6)]
    np.testing.assert_allclose([o[0] for o in outs], [0.25, 0.5, 0.75, 1.0, 1.0, 1.0])
    assert ramp.done
    with pytest.raises(ValueError, match="ramp steps"):
        StartRamp(np.zeros(2), steps=0)


def test_exponential_smoothing():
    smooth = ExponentialSmoother(0.5)
    assert smooth(np.array([2.0]))[0] == 2.0  # first sample passes through
    assert smooth(np.array([0.0]))[0] == 1.0
    assert smooth(np.array([0.0]))[0] == 0.5
    smooth.reset()
    assert smooth(np.array([4.0]))[0] == 4.0
    with pytest.raises(ValueError, match=r"alpha must be in \(0, 1\]"):
        ExponentialSmoother(0.0)
