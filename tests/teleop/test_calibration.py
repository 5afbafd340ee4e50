import numpy as np
import pytest

from lerobot_hemidiff.teleop.calibration import (
    GelloCalibration,
    fit_offsets,
    gripper_fraction,
    radians_to_ticks,
)
from lerobot_hemidiff.teleop.config_bi_gello import (
    ALOHA_START_POSE,
    ARM_JOINT_NAMES,
    ARM_MOTOR_NAMES,
    SIGN_CHECK_POSE,
)

NAMES = list(ARM_JOINT_NAMES)


def synthetic_ticks(pose, offsets, signs, grip_ticks):
    """What a GELLO built with `offsets`/`signs` reads at `pose`: invert q = (ticks/2048*pi - offset) * sign."""
    return np.append(radians_to_ticks(np.asarray(pose) * signs + offsets), grip_ticks)


def test_recovers_known_offsets_and_signs_from_raw_ticks():
    rng = np.random.default_rng(3)
    for _ in range(20):
        offsets = rng.integers(-8, 9, 6) * np.pi / 2
        signs = rng.choice([-1.0, 1.0], 6)
        # the operator places the arm only approximately (up to 0.1 rad off each pose)
        pose_a = np.array(ALOHA_START_POSE) + rng.uniform(-0.1, 0.1, 6)
        pose_b = np.array(SIGN_CHECK_POSE) + rng.uniform(-0.1, 0.1, 6)
        ticks_a = synthetic_ticks(pose_a, offsets, signs, 2900)
        ticks_b = synthetic_ticks(pose_b, offsets, signs, 2100)
        fitted = GelloCalibration.fit(ticks_a, ticks_b, ALOHA_START_POSE, SIGN_CHECK_POSE, NAMES)
        np.testing.assert_allclose(fitted.offsets, offsets)
        np.testing.assert_array_equal(fitted.signs, signs)
        assert (fitted.gripper_open_ticks, fitted.gripper_closed_ticks) == (2900, 2100)
        # the fitted calibration reads the true pose back, to within one tick
        np.testing.assert_allclose(fitted.positions(ticks_a)[:6], pose_a, atol=2 * np.pi / 4096)


def test_offset_search_is_in_multiples_of_half_pi():
    offsets = fit_offsets(radians_to_ticks([0.3 + 3 * np.pi / 2, -0.2 - np.pi]), [0.3, -0.2], np.ones(2), ["a", "b"])
    np.testing.assert_allclose(offsets, [3 * np.pi / 2, -np.pi])


def test_refuses_a_pose_that_is_far_from_the_calibration_pose():
    ticks = radians_to_ticks([0.0, 0.7])  # 0.7 rad from the expected 0: no multiple of pi/2 explains it
    with pytest.raises(ValueError, match=r"too far from it: b \(0.70 rad\)"):
        fit_offsets(ticks, [0.0, 0.0], np.ones(2), ["a", "b"])


def test_refuses_poses_that_do_not_move_a_joint():
    pose_b = list(SIGN_CHECK_POSE)
    pose_b[0] = ALOHA_START_POSE[0]
    ticks = synthetic_ticks(ALOHA_START_POSE, np.zeros(6), np.ones(6), 2000)
    with pytest.raises(ValueError, match=r"do not move \['waist'\]"):
        GelloCalibration.fit(ticks, ticks, ALOHA_START_POSE, pose_b, NAMES)


def test_refuses_an_unmoved_gripper_trigger():
    a = synthetic_ticks(ALOHA_START_POSE, np.zeros(6), np.ones(6), 2000)
    b = synthetic_ticks(SIGN_CHECK_POSE, np.zeros(6), np.ones(6), 2010)
    with pytest.raises(ValueError, match="squeeze and release the trigger"):
        GelloCalibration.fit(a, b, ALOHA_START_POSE, SIGN_CHECK_POSE, NAMES)


@pytest.mark.parametrize(("closed", "opened"), [(2000, 2800), (2800, 2000)])
def test_gripper_maps_to_unit_interval_and_clips(closed, opened):
    span = opened - closed
    ticks = np.array([closed, closed + span / 4, closed + span / 2, opened, opened + span, closed - span])
    np.testing.assert_allclose(gripper_fraction(ticks, closed, opened), [0.0, 0.25, 0.5, 1.0, 1.0, 0.0])


def test_motor_calibration_round_trip_through_lerobot_json(tmp_path):
    import draccus
    from lerobot.motors import MotorCalibration

    calib = GelloCalibration(
        offsets=np.array([0, 1, -2, 3, 4, -4]) * np.pi / 2, signs=[1, -1, 1, -1, 1, 1],
        gripper_closed_ticks=2700, gripper_open_ticks=1900,
    )
    entries = calib.to_motor_calibration(list(ARM_MOTOR_NAMES), [1, 2, 3, 4, 5, 6, 7])
    path = tmp_path / "c.json"
    with open(path, "w") as f, draccus.config_type("json"):
        draccus.dump(entries, f)
    with open(path) as f, draccus.config_type("json"):
        loaded = draccus.load(dict[str, MotorCalibration], f)
    back = GelloCalibration.from_motor_calibration(loaded, list(ARM_MOTOR_NAMES))
    np.testing.assert_allclose(back.offsets, calib.offsets)
    np.testing.assert_array_equal(back.signs, calib.signs)
    assert (back.gripper_closed_ticks, back.gripper_open_ticks) == (2700, 1900)
    assert loaded["shoulder"].homing_offset == 1024 and loaded["shoulder"].drive_mode == 1


def test_ticks_is_the_inverse_of_positions():
    calib = GelloCalibration(np.full(6, -np.pi), -np.ones(6), 1000, 1800)
    pose = np.array([0.1, -0.5, 1.0, 0.0, 0.3, -1.2, 0.25])
    np.testing.assert_allclose(calib.positions(calib.ticks(pose)), pose, atol=np.pi / 2048)
