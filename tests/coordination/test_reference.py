"""The demonstrations' reference: sliding-window mean, rotation averaging, recovery of a known relative pose,
step lookup, phase matching, the dataset loader and the state-dict round trip."""

import math

import numpy as np
import pytest
import torch
from coordination_helpers import (
    cartesian_joints,
    pose,
    random_joints,
    rotation_about,
    write_lerobot_dataset,
)

from lerobot_hemidiff.coordination import (
    DemonstrationReference,
    load_episodes,
    mean_rotation,
    sliding_window_mean,
)


def test_sliding_window_mean_on_a_known_sequence():
    x = torch.arange(7, dtype=torch.float32)
    torch.testing.assert_close(sliding_window_mean(x, 3), torch.tensor([0.5, 1, 2, 3, 4, 5, 5.5]))
    torch.testing.assert_close(sliding_window_mean(x, 5), torch.tensor([1, 1.5, 2, 3, 4, 4.5, 5]))
    torch.testing.assert_close(sliding_window_mean(x, 1), x)
    two_d = torch.stack([x, 10 * x], -1).reshape(7, 2, 1)
    torch.testing.assert_close(sliding_window_mean(two_d, 3)[:, 1, 0], 10 * sliding_window_mean(x, 3))
    with pytest.raises(ValueError, match="positive odd number"):
        sliding_window_mean(x, 4)


def _constant_relative_episodes(relative: torch.Tensor, lengths, seed=0):
    """Cartesian-robot episodes with random left TCP poses and the right TCP at ``left @ relative``."""
    g = torch.Generator().manual_seed(seed)
    base_left = pose(torch.eye(3), torch.tensor([-0.5, 0.0, 0.0]))
    base_right = pose(rotation_about([0.0, 0.0, 1.0], math.pi / 2), torch.tensor([0.5, 0.1, 0.0]))
    episodes = []
    for n in lengths:
        left_local = pose(rotation_about(torch.randn(n, 3, generator=g), 0.5), torch.randn(n, 3, generator=g) * 0.1)
        right_local = torch.linalg.inv(base_right) @ base_left @ left_local @ relative
        episodes.append(cartesian_joints(left_local, right_local).numpy())
    return episodes


def test_reference_recovers_a_known_constant_relative_pose(cartesian_kinematics):
    relative = pose(rotation_about([1.0, 2.0, 0.5], 0.7), torch.tensor([0.25, -0.05, 0.1]))
    episodes = _constant_relative_episodes(relative, lengths=(12, 9, 15))
    reference = DemonstrationReference.from_episodes(cartesian_kinematics, episodes, window=5)
    assert len(reference) == 15
    torch.testing.assert_close(reference.translation, relative[:3, 3].expand(15, 3), atol=1e-5, rtol=0)
    torch.testing.assert_close(reference.rotation, relative[:3, :3].expand(15, 3, 3), atol=1e-5, rtol=0)


def test_time_indexed_mean_holds_short_episodes_at_their_final_pose(cartesian_kinematics):
    first = pose(torch.eye(3), torch.tensor([0.2, 0.0, 0.0]))
    second = pose(torch.eye(3), torch.tensor([0.0, 0.4, 0.0]))
    episodes = _constant_relative_episodes(first, (3,)) + _constant_relative_episodes(second, (6,), seed=1)
    reference = DemonstrationReference.from_episodes(cartesian_kinematics, episodes, window=1)
    torch.testing.assert_close(reference.translation, torch.tensor([0.1, 0.2, 0.0]).expand(6, 3), atol=1e-5, rtol=0)


def test_window_pools_neighbouring_steps(cartesian_kinematics):
    # One episode whose relative translation ramps by 1 cm per step: the window-3 mean is the ramp, truncated at the ends.
    g = torch.Generator().manual_seed(0)
    left = pose(rotation_about(torch.randn(6, 3, generator=g), 0.3), torch.zeros(6, 3))
    base_left = pose(torch.eye(3), torch.tensor([-0.5, 0.0, 0.0]))
    base_right = pose(rotation_about([0.0, 0.0, 1.0], math.pi / 2), torch.tensor([0.5, 0.1, 0.0]))
    ramp = torch.zeros(6, 3)
    ramp[:, 0] = 0.01 * torch.arange(6)
    right = torch.linalg.inv(base_right) @ base_left @ left @ pose(torch.eye(3).expand(6, 3, 3), ramp)
    reference = DemonstrationReference.from_episodes(cartesian_kinematics, [cartesian_joints(left, right)], window=3)
    torch.testing.assert_close(reference.translation[:, 0], sliding_window_mean(ramp[:, 0], 3), atol=1e-5, rtol=0)


def test_averaged_rotation_is_a_proper_rotation(robot_kinematics):
    episodes = [random_joints(20, seed=s).numpy() for s in range(4)]
    reference = DemonstrationReference.from_episodes(robot_kinematics, episodes, window=5)
    R = reference.rotation.double()
    torch.testing.assert_close(R.transpose(-1, -2) @ R, torch.eye(3, dtype=torch.float64).expand(20, 3, 3), atol=1e-5, rtol=0)
    torch.testing.assert_close(torch.linalg.det(R), torch.ones(20, dtype=torch.float64), atol=1e-5, rtol=0)


def test_mean_rotation_of_symmetric_perturbations_is_the_centre():
    centre = rotation_about([0.3, -1.0, 0.2], 2.0)
    samples = torch.stack([centre @ rotation_about([0.0, 1.0, 0.0], a) for a in (-0.4, 0.4, -0.1, 0.1)])
    from pytorch_kinematics.transforms import matrix_to_quaternion

    q = matrix_to_quaternion(samples).double()
    q[1] = -q[1]  # the sign of a quaternion must not matter
    outer = (q.unsqueeze(-1) * q.unsqueeze(-2)).mean(0)
    torch.testing.assert_close(mean_rotation(outer), centre, atol=1e-5, rtol=0)


def test_at_steps_clamps_and_match_phase_finds_the_nearest_mean_proprio():
    T = 10
    proprio = torch.arange(T, dtype=torch.float32).unsqueeze(-1).expand(T, 14).clone()
    reference = DemonstrationReference(torch.arange(T * 3.0).reshape(T, 3), torch.eye(3).expand(T, 3, 3), proprio)
    t, R = reference.at_steps(torch.tensor([[-3, 0, 4], [9, 10, 50]]))
    assert t.shape == (2, 3, 3) and R.shape == (2, 3, 3, 3)
    torch.testing.assert_close(t[:, :, 0], torch.tensor([[0.0, 0.0, 12.0], [27.0, 27.0, 27.0]]))
    steps = reference.match_phase(torch.stack([torch.full((14,), 3.2), torch.full((14,), 8.9), torch.full((14,), -5.0)]))
    assert steps.tolist() == [3, 9, 0]
    with pytest.raises(ValueError, match=r"proprioception must be \(B, 14\)"):
        reference.match_phase(torch.zeros(2, 12))


def test_state_dict_round_trip_into_an_empty_reference(robot_kinematics):
    episodes = [random_joints(7, seed=s).numpy() for s in range(3)]
    states = [e + 0.01 for e in episodes]
    reference = DemonstrationReference.from_episodes(robot_kinematics, episodes, states, window=5)
    empty = DemonstrationReference()
    with pytest.raises(RuntimeError, match="reference is empty"):
        empty.at_steps(torch.tensor([0]))
    empty.load_state_dict(reference.state_dict())
    for name in ("translation", "rotation", "proprio"):
        torch.testing.assert_close(getattr(empty, name), getattr(reference, name), rtol=0, atol=0)
    torch.testing.assert_close(reference.proprio, sliding_window_mean(torch.from_numpy(np.mean(states, 0)), 5))


def test_bad_episodes_are_named(robot_kinematics):
    with pytest.raises(ValueError, match="no demonstration episodes"):
        DemonstrationReference.from_episodes(robot_kinematics, [])
    with pytest.raises(ValueError, match=r"episodes \[1\] have no frames"):
        DemonstrationReference.from_episodes(robot_kinematics, [np.zeros((3, 14)), np.zeros((0, 14))])
    with pytest.raises(ValueError, match="as long as its actions"):
        DemonstrationReference.from_episodes(robot_kinematics, [np.zeros((3, 14))], [np.zeros((2, 14))])


def test_load_episodes_reads_a_lerobot_dataset(tmp_path):
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    rng = np.random.default_rng(0)
    written = [rng.normal(size=(length, 14)).astype(np.float32) for length in (4, 6, 5)]
    write_lerobot_dataset(tmp_path / "ds", written, [a + 1 for a in written])
    sources = (
        tmp_path / "ds",
        str(tmp_path / "ds"),
        LeRobotDatasetMetadata("local/coordination_test", root=tmp_path / "ds"),
        LeRobotDataset("local/coordination_test", root=tmp_path / "ds"),
    )
    for source in sources:
        actions, states = load_episodes(source)
        assert [len(a) for a in actions] == [4, 6, 5]
        for got, want, state in zip(actions, written, states):
            assert got.dtype == np.float32
            np.testing.assert_array_equal(got, want)
            np.testing.assert_array_equal(state, want + 1)
    with pytest.raises(FileNotFoundError, match="not a LeRobot dataset root"):
        load_episodes(tmp_path)
    with pytest.raises(KeyError, match=r"no feature\(s\) \['observation.effort'\]"):
        load_episodes(tmp_path / "ds", state_key="observation.effort")

