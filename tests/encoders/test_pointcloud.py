import re

import pytest
import torch

from lerobot_hemidiff.encoders import PointCloudEncoder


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
