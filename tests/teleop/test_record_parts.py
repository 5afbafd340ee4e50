"""Recorder pieces that need no dataset: the episode loop, controls, the start check and the atomic commit."""

import os
from pathlib import Path

import numpy as np
import pytest

from lerobot_hemidiff.cli.record import (
    AutoControls,
    ReplayOperator,
    ScriptedControls,
    ScriptedOperator,
    commit_episode,
    leader_vector,
    recover_dataset,
    run_episode,
    start_leader,
)
from lerobot_hemidiff.teleop import BIMANUAL_ACTION_NAMES, LeaderFollowerMismatchError
from lerobot_hemidiff.teleop.virtual_gello import VirtualGello, VirtualGelloConfig


@pytest.fixture(scope="module")
def env():
    import gymnasium as gym

    import gym_bimanual  # noqa: F401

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


def _write(text):
    def write(directory: Path):
        (directory / "meta").mkdir(parents=True, exist_ok=True)
        (directory / "data").mkdir(exist_ok=True)
        (directory / "meta" / "info.json").write_text(text)
        (directory / "data" / f"{text}.parquet").write_text(text)

    return write


def test_commit_swaps_in_a_complete_copy_and_leaves_old_files_untouched(tmp_path):
    root = tmp_path / "ds"
    commit_episode(root, _write("one"))
    first = root / "data" / "one.parquet"
    inode = os.stat(first).st_ino
    commit_episode(root, _write("two"))
    assert (root / "meta" / "info.json").read_text() == "two"
    assert first.read_text() == "one" and os.stat(first).st_ino == inode  # hard-linked, not rewritten
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]  # no staging left


def test_a_crash_while_writing_leaves_the_dataset_as_it_was(tmp_path):
    root = tmp_path / "ds"
    commit_episode(root, _write("one"))

    def crash(directory: Path):
        (directory / "meta" / "info.json").write_text("half written")
        raise RuntimeError("killed")

    with pytest.raises(RuntimeError):
        commit_episode(root, crash)
    assert (root / "meta" / "info.json").read_text() == "one"
    recover_dataset(root)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]


def test_recover_rolls_back_a_swap_interrupted_between_renames(tmp_path):
    root = tmp_path / "ds"
    commit_episode(root, _write("one"))
    os.rename(root, tmp_path / ".ds.previous")  # as if killed right after the first rename
    (tmp_path / ".ds.staging").mkdir()
    recover_dataset(root)
    assert (root / "meta" / "info.json").read_text() == "one"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]
