"""The coordination energy: rotation angle, finite gradients at zero error, unnormalisation, weights."""

import math

import pytest
import torch
from coordination_helpers import (
    cartesian_joints,
    pose,
    random_rotations,
    rotation_about,
)

from lerobot_hemidiff.coordination import (
    CoordinationEnergy,
    relative_pose_errors,
    rotation_angle,
)


@pytest.mark.parametrize("angle", [0.0, 1e-4, 0.3, 1.0, 2.5, math.pi - 1e-3])
def test_rotation_angle_is_the_geodesic_angle(angle):
    axes = torch.nn.functional.normalize(torch.randn(5, 3, generator=torch.Generator().manual_seed(0)), dim=-1)
    R = rotation_about(axes, angle)
    # Relative: a float32 acos of the trace is off by the whole angle at 1e-4 rad (cos rounds to 1). The atol covers
    # the 1e-6 rad that the sin^2 floor (kept for finite gradients) leaves at the identity.
    torch.testing.assert_close(rotation_angle(R), torch.full((5,), angle), atol=2e-6, rtol=1e-3)


def test_rotation_angle_gradient_is_finite_and_zero_at_the_identity():
    R = torch.eye(3).repeat(4, 1, 1).requires_grad_(True)
    (grad,) = torch.autograd.grad(rotation_angle(R).square().sum(), R)
    assert torch.isfinite(grad).all() and grad.abs().max() < 1e-5


def _energy(kinematics, weights=(1.0, 1.0)):
    low, high = -torch.ones(14) * 2, torch.ones(14) * 2
    return CoordinationEnergy(kinematics, low, high, *weights)


def test_energy_is_zero_at_the_reference_and_its_gradient_finite(robot_kinematics):
    energy = _energy(robot_kinematics)
    x = (torch.rand(2, 4, 14, generator=torch.Generator().manual_seed(0)) * 2 - 1).requires_grad_(True)
    relative = robot_kinematics.relative_pose(energy.unnormalize(x)).detach()
    value = energy(x, relative[..., :3, 3], relative[..., :3, :3])
    assert value.shape == (2,) and value.abs().max() < 1e-8
    (grad,) = torch.autograd.grad(value.sum(), x)
    assert torch.isfinite(grad).all() and grad.abs().max() < 1e-3


def test_energy_is_the_weighted_translation_and_rotation_error(cartesian_kinematics):
    # Cartesian robot: left TCP at its base, right TCP placed so the relative pose is a known (R, t).
    base_left = pose(torch.eye(3), torch.tensor([-0.5, 0.0, 0.0]))
    rotation = rotation_about([0.0, 0.0, 1.0], 0.4)
    relative = pose(rotation, torch.tensor([0.3, -0.1, 0.2]))
    yaw = rotation_about([0.0, 0.0, 1.0], math.pi / 2)
    base_right = pose(yaw, torch.tensor([0.5, 0.1, 0.0]))
    right_local = torch.linalg.inv(base_right) @ base_left @ relative
    q = cartesian_joints(pose(torch.eye(3), torch.zeros(3)), right_local)
    energy = CoordinationEnergy(cartesian_kinematics, -torch.ones(14) * 3, torch.ones(14) * 3, 2.0, 0.5)
    x = (q - energy.action_min) / (energy.action_max - energy.action_min) * 2 - 1
    ref_t = torch.tensor([0.3, -0.1, 0.2]) + torch.tensor([0.0, 0.05, 0.0])
    ref_R = rotation_about([0.0, 0.0, 1.0], 0.1)
    terms = energy.per_action(x, ref_t, ref_R)
    torch.testing.assert_close(terms["translation_error"], torch.tensor(0.05), atol=1e-5, rtol=0)
    torch.testing.assert_close(terms["rotation_error"], torch.tensor(0.3), atol=1e-5, rtol=0)
    torch.testing.assert_close(terms["energy"], torch.tensor(2.0 * 0.05**2 + 0.5 * 0.3**2), atol=1e-5, rtol=0)
    errors = relative_pose_errors(cartesian_kinematics.relative_pose(q), ref_t, ref_R)
    torch.testing.assert_close(torch.stack(errors), torch.tensor([0.05, 0.3]), atol=1e-5, rtol=0)


def test_unnormalize_is_lerobots_min_max_inverse(robot_kinematics):
    low, high = torch.linspace(-2, 0, 14), torch.linspace(1, 3, 14)
    high[3] = low[3]  # a constant dimension maps to its min, as in LeRobot
    energy = CoordinationEnergy(robot_kinematics, low, high)
    x = torch.tensor([-1.0, 0.0, 1.0]).repeat_interleave(14).reshape(3, 14)
    a = energy.unnormalize(x)
    torch.testing.assert_close(a[0], low)
    torch.testing.assert_close(a[2, torch.arange(14) != 3], high[torch.arange(14) != 3])
    torch.testing.assert_close(a[1, 0], (low[0] + high[0]) / 2)
    assert a[2, 3] == pytest.approx(low[3].item(), abs=1e-6)


def test_energy_without_action_range_or_with_bad_input_raises(robot_kinematics):
    energy = CoordinationEnergy(robot_kinematics, None, None)
    refs = torch.zeros(1, 2, 3), torch.eye(3).expand(1, 2, 3, 3)
    with pytest.raises(RuntimeError, match="no action range"):
        energy(torch.zeros(1, 2, 14), *refs)
    energy.load_state_dict(_energy(robot_kinematics).state_dict())
    assert torch.isfinite(energy(torch.zeros(1, 2, 14), *refs)).all()
    with pytest.raises(ValueError, match=r"expected a chunk \(B, H, D\)"):
        energy(torch.zeros(2, 14), *refs)
    with pytest.raises(ValueError, match="actions have 12 dims"):
        energy(torch.zeros(1, 2, 12), *refs)
    with pytest.raises(ValueError, match="weights must be >= 0"):
        CoordinationEnergy(robot_kinematics, None, None, -1.0, 1.0)
    with pytest.raises(ValueError, match="both action_min and action_max"):
        CoordinationEnergy(robot_kinematics, torch.zeros(14), None)


def test_random_rotation_errors_match_rotation_angle():
    R_a, R_b = random_rotations(8, seed=1), random_rotations(8, seed=2)
    T_rel = pose(R_a, torch.zeros(8, 3))
    _, rotation_error = relative_pose_errors(T_rel, torch.zeros(8, 3), R_b)
    cos = ((R_b.transpose(-1, -2) @ R_a).diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2
    torch.testing.assert_close(rotation_error, torch.acos(cos.clamp(-1, 1)), atol=1e-3, rtol=0)
