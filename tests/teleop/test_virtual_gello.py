import numpy as np
import pytest

from lerobot_hemidiff.teleop import BIMANUAL_ACTION_NAMES, LeaderFollowerMismatchError
from lerobot_hemidiff.teleop.virtual_gello import VirtualGello, VirtualGelloConfig


def make(tmp_path, **kw) -> VirtualGello:
    virtual = VirtualGello(VirtualGelloConfig(**kw), tmp_path)
    virtual.connect_and_calibrate()
    return virtual


def test_calibration_recovers_the_simulated_assembly(tmp_path):
    virtual = make(tmp_path, seed=7, noise_ticks=2.0)
    for arm, bus in zip((virtual.teleop.left_arm, virtual.teleop.right_arm), virtual.buses, strict=True):
        fitted = arm._joint_calibration
        np.testing.assert_allclose(fitted.offsets, bus.assembly.offsets)
        np.testing.assert_array_equal(fitted.signs, bus.assembly.signs)
        assert abs(fitted.gripper_open_ticks - bus.assembly.gripper_open_ticks) <= 8


def test_readings_are_quantised_delayed_and_smoothed(tmp_path):
    virtual = make(tmp_path, latency_steps=2, noise_ticks=0.0, smoothing_alpha=1.0)
    a = np.linspace(-0.5, 0.5, 14)
    a[[6, 13]] = [0.2, 0.9]
    b = a + 0.3
    b[[6, 13]] = [0.6, 0.1]
    virtual.hold(a, settle=True)
    out = [virtual.teleop.get_action()]
    for _ in range(3):
        virtual.hold(b)
        out.append(virtual.teleop.get_action())
    values = np.array([list(o.values()) for o in out])
    assert tuple(out[0]) == BIMANUAL_ACTION_NAMES
    # two steps of latency: the reading reaches b at the third hold, to within half a tick (+ gripper rounding)
    np.testing.assert_allclose(values[:3], np.tile(a, (3, 1)), atol=np.pi / 4096 + 2e-3)
    np.testing.assert_allclose(values[3], b, atol=np.pi / 4096 + 2e-3)
    # joints land on the 4096 ticks/rev grid (offsets are whole multiples of 1024 ticks), the intent did not
    in_ticks = values[0][:6] * 4096 / (2 * np.pi)
    np.testing.assert_allclose(in_ticks, np.rint(in_ticks), atol=1e-6)
    assert not np.allclose(a[:6] * 4096 / (2 * np.pi), np.rint(a[:6] * 4096 / (2 * np.pi)), atol=1e-6)


def test_smoothing_lags_a_step_change(tmp_path):
    virtual = make(tmp_path, latency_steps=0, noise_ticks=0.0, smoothing_alpha=0.5)
    virtual.hold(np.zeros(14), settle=True)
    virtual.teleop.get_action()
    virtual.hold(np.full(14, 0.4))
    assert virtual.teleop.get_action()["left_elbow.pos"] == pytest.approx(0.2, abs=2e-3)


def test_start_check_applies_to_the_virtual_leader(tmp_path):
    virtual = make(tmp_path)
    virtual.hold(np.zeros(14), settle=True)
    follower = dict.fromkeys(BIMANUAL_ACTION_NAMES, 0.0)
    follower["left_wrist_angle.pos"] = 1.0
    with pytest.raises(LeaderFollowerMismatchError, match="wrist_angle"):
        virtual.teleop.send_feedback(follower)
