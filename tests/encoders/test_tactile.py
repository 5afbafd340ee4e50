import re

import pytest
import torch
from torch import nn

from lerobot_hemidiff.encoders import TactileEncoder


def test_tactile_output_shape_group_norm_and_parameter_count():
    encoder = TactileEncoder()
    assert encoder(torch.rand(5, 16, 16, 4)).shape == (5, 64)
    assert encoder.output_dim == 64
    assert any(isinstance(m, nn.GroupNorm) for m in encoder.modules())
    assert not any(isinstance(m, nn.BatchNorm2d) for m in encoder.modules())
    # conv 4->16 and 16->32 (3x3 + bias), two GroupNorms, Linear 32->64.
    expected = (4 * 9 * 16 + 16) + 32 + (16 * 9 * 32 + 32) + 64 + (32 * 64 + 64)
    assert sum(p.numel() for p in encoder.parameters()) == expected


def test_tactile_custom_shape_and_channels():
    encoder = TactileEncoder(pad_shape=(8, 12, 2), feature_dim=10, channels=(12, 24, 20))
    assert encoder(torch.rand(3, 8, 12, 2)).shape == (3, 10)


def test_tactile_reads_every_pad_and_each_sample_independently():
    encoder = TactileEncoder().eval()
    pads = torch.rand(2, 16, 16, 4)
    base = encoder(pads)
    for pad in range(4):
        pressed = pads.clone()
        pressed[0, 4:8, 4:8, pad] += 3.0
        out = encoder(pressed)
        assert not torch.allclose(out[0], base[0]), pad
        torch.testing.assert_close(out[1], base[1])


def test_tactile_gradient_flows():
    encoder = TactileEncoder()
    pads = torch.rand(4, 16, 16, 4, requires_grad=True)
    encoder(pads).pow(2).sum().backward()
    for name, p in encoder.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name
    assert pads.grad.abs().sum() > 0


def test_tactile_rejects_channels_first():
    encoder = TactileEncoder()
    message = "TactileEncoder expects (B, 16, 16, 4) tactile pads, got (2, 4, 16, 16)"
    with pytest.raises(ValueError, match=re.escape(message)):
        encoder(torch.rand(2, 4, 16, 16))
