import re

import pytest
import torch

from lerobot_hemidiff.encoders import PointCloudEncoder, PointSampler

BOX = ((-0.5, -0.5, 0.0), (0.5, 0.5, 0.5))


def dp3_encoder(xyz_only: bool) -> PointCloudEncoder:
    """DP3's recipe: crop to BOX, 64 points by FPS; the batch's normalised xyz is in metres here (scale 1)."""
    sampler = PointSampler(6, xyz_only=xyz_only, num_points=64, workspace_box=BOX)
    sampler.set_xyz_to_metres(torch.ones(3), torch.zeros(3))
    return PointCloudEncoder(in_channels=6, sampler=sampler).eval()


def test_output_shape_and_default_parameter_count():
    encoder = PointCloudEncoder(in_channels=6)
    out = encoder(torch.rand(4, 128, 6) * 2 - 1)
    assert out.shape == (4, 64)
    assert encoder.output_dim == 64
    # DP3: 6->64->128->256 (Linear + LayerNorm each), Linear 256->64 + LayerNorm.
    expected = (6 * 64 + 64) + 128 + (64 * 128 + 128) + 256 + (128 * 256 + 256) + 512 + (256 * 64 + 64) + 128
    assert sum(p.numel() for p in encoder.parameters()) == expected == 59264


def test_semantic_channels_custom_widths_and_any_point_count():
    encoder = PointCloudEncoder(in_channels=3 + 5, feature_dim=32, hidden_dims=(16, 48))
    assert encoder(torch.rand(2, 512, 8)).shape == (2, 32)
    assert encoder(torch.rand(2, 7, 8)).shape == (2, 32)


def test_permutation_invariance():
    encoder = PointCloudEncoder(in_channels=6)
    points = torch.rand(3, 256, 6) * 2 - 1
    shuffled = points[:, torch.randperm(256)]
    torch.testing.assert_close(encoder(shuffled), encoder(points))


def test_output_depends_on_points():
    encoder = PointCloudEncoder(in_channels=3)
    points = torch.rand(2, 64, 3)
    moved = points.clone()
    moved[0] += 0.5
    out, out_moved = encoder(points), encoder(moved)
    assert not torch.allclose(out[0], out_moved[0])
    torch.testing.assert_close(out[1], out_moved[1])


def test_gradient_reaches_every_parameter_and_the_input():
    encoder = PointCloudEncoder(in_channels=6)
    points = torch.rand(4, 64, 6, requires_grad=True)
    (encoder(points) ** 2).sum().backward()
    for name, p in encoder.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name
    assert points.grad.abs().sum() > 0


def test_wrong_channel_count_names_expected_and_got_shapes():
    encoder = PointCloudEncoder(in_channels=6)
    with pytest.raises(ValueError, match=re.escape("PointCloudEncoder expects (B, N, 6) points, got (4, 512, 3)")):
        encoder(torch.rand(4, 512, 3))
    with pytest.raises(ValueError, match=re.escape("got (512, 6)")):
        encoder(torch.rand(512, 6))
    with pytest.raises(ValueError, match="at least one point"):
        encoder(torch.rand(2, 0, 6))
    with pytest.raises(TypeError, match="floating-point points, got dtype torch.int64"):
        encoder(torch.zeros(2, 8, 6, dtype=torch.long))


@pytest.mark.parametrize(("xyz_only", "mlp_inputs"), [(True, 3), (False, 6)])
def test_dp3_encoder_reads_xyz_or_xyz_and_colour_of_a_larger_raw_cloud(xyz_only, mlp_inputs):
    encoder = dp3_encoder(xyz_only)
    assert encoder.point_mlp[0].in_features == mlp_inputs
    assert encoder(torch.rand(4, 1000, 6) * 2 - 1).shape == (4, 64)
    with pytest.raises(ValueError, match=re.escape("expects (B, N, 6) points, got (4, 1000, 3)")):
        encoder(torch.rand(4, 1000, 3))


def test_dp3_encoder_sees_only_the_points_in_its_crop():
    encoder = dp3_encoder(xyz_only=False)
    points = torch.rand(2, 300, 6) * 2 - 1
    outside = ((points[..., :3] < torch.tensor(BOX[0])) | (points[..., :3] > torch.tensor(BOX[1]))).any(dim=-1)
    moved = points.clone()
    moved[outside] = torch.tensor([3.0, 3.0, 3.0, 1.0, 1.0, 1.0])  # elsewhere outside, another colour
    torch.testing.assert_close(encoder(moved), encoder(points))
    inside = (~outside[0]).nonzero()[0, 0]
    moved[0, inside, :3] = torch.tensor([0.45, -0.45, 0.05])
    assert not torch.allclose(encoder(moved)[0], encoder(points)[0])
