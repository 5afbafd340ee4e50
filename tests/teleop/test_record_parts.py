"""Recorder pieces that need no dataset: the episode loop, controls, operators and the start check."""

import numpy as np
import pytest

from lerobot_hemidiff.workflows.record import (
    AutoControls,
    ReplayOperator,
    ScriptedControls,
    ScriptedOperator,
    leader_vector,
    run_episode,
    start_leader,
)
from lerobot_hemidiff.teleop import BIMANUAL_ACTION_NAMES, LeaderFollowerMismatchError
from lerobot_hemidiff.teleop.virtual_gello import VirtualGello, VirtualGelloConfig


@pytest.fixture(scope="module")
def env():
    import gym_bimanual  # noqa: F401
    import gymnasium as gym

    made = gym.make("gym_bimanual/LiftTray-v0", modalities=())
    yield made
    made.close()


@pytest.fixture
def virtual(tmp_path):
    v = VirtualGello(VirtualGelloConfig(seed=1), tmp_path)
    v.connect_and_calibrate()
    return v


def test_virtual_gello_with_scripted_operator_records_a_successful_episode(env, virtual):
    operator = ScriptedOperator(env, np.random.default_rng(0))
    episode = run_episode(env, virtual.teleop, AutoControls(), seed=0, max_steps=100, operator=operator, virtual=virtual)
    assert episode.outcome == "save" and episode.success
    assert 10 < len(episode.frames) < 100
    obs, action = episode.frames[0]
    assert action.shape == (14,) and action.dtype == np.float32
    # the first command starts at the follower's pose (the ramp), not wherever the leader is
    np.testing.assert_allclose(action, obs["agent_pos"], atol=0.05)


def test_a_key_ends_the_episode_early(env, virtual):
    operator = ReplayOperator(np.tile(env.reset(seed=0)[0]["agent_pos"], (5, 1)))
    controls = ScriptedControls([None, None, None, "discard"])
    episode = run_episode(env, virtual.teleop, controls, seed=0, max_steps=50, operator=operator, virtual=virtual)
    assert (episode.outcome, len(episode.frames)) == ("discard", 3)
    assert ScriptedControls([]).poll(recording=False) == "quit"
    with pytest.raises(ValueError, match="unknown commands"):
        ScriptedControls(["stop"])


def test_start_check_refuses_a_far_leader(virtual):
    follower = np.zeros(14)
    far = follower.copy()
    far[2] = 1.2  # left elbow
    virtual.hold(far, settle=True)
    with pytest.raises(LeaderFollowerMismatchError, match="left arm: .* elbow.pos off by"):
        start_leader(virtual.teleop, follower)


class PlainLeader:
    """A joint-space teleoperator without follower feedback (like lerobot's own leaders)."""

    def __init__(self, pose):
        self.pose = pose

    def get_action(self):
        return dict(zip(BIMANUAL_ACTION_NAMES, self.pose, strict=True))

    def send_feedback(self, feedback):
        raise NotImplementedError


def test_start_check_and_ramp_for_a_teleoperator_without_feedback():
    ramp = start_leader(PlainLeader(np.full(14, 0.5)), np.zeros(14))
    assert ramp is not None
    np.testing.assert_allclose(ramp(np.full(14, 0.5)), np.full(14, 0.05))
    with pytest.raises(LeaderFollowerMismatchError):
        start_leader(PlainLeader(np.full(14, 0.9)), np.zeros(14))


def test_leader_vector_orders_keys_and_names_missing_ones():
    action = dict(zip(reversed(BIMANUAL_ACTION_NAMES), range(14), strict=True))
    np.testing.assert_array_equal(leader_vector(action), np.arange(14)[::-1])
    with pytest.raises(KeyError, match="right_gripper.pos"):
        leader_vector({k: 0.0 for k in BIMANUAL_ACTION_NAMES[:-1]})
    with pytest.raises(ValueError, match=r"\(T, 14\)"):
        ReplayOperator(np.zeros((3, 7)))


def test_keyboard_controls_read_single_keys_from_a_terminal():
    import os
    import termios

    from lerobot_hemidiff.workflows.record import KeyboardControls

    master, slave = os.openpty()
    with os.fdopen(slave, "r") as terminal:
        before = termios.tcgetattr(terminal)
        controls = KeyboardControls(terminal)
        try:
            assert controls.poll(recording=True) is None
            os.write(master, b"sxEq")  # no Enter needed; unknown keys are ignored, case does not matter
            assert [controls.poll(recording=True) for _ in range(4)] == ["start", None, "save", "quit"]
        finally:
            controls.close()
        assert termios.tcgetattr(terminal) == before  # the terminal is restored
    os.close(master)


def test_keyboard_controls_need_a_terminal(tmp_path):
    from lerobot_hemidiff.workflows.record import KeyboardControls

    with open(tmp_path / "f", "w+") as not_a_tty, pytest.raises(RuntimeError, match="--controls=auto"):
        KeyboardControls(not_a_tty)
