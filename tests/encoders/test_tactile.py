import re

import pytest
import torch
from torch import nn

from lerobot_hemidiff.encoders import StateEncoder, TactileEncoder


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


def test_state_identity_passes_values_through():
    encoder = StateEncoder(state_dim=14)
    state = torch.randn(6, 14)
    assert encoder.output_dim == 14
    assert torch.equal(encoder(state), state)
    assert sum(p.numel() for p in encoder.parameters()) == 0


def test_state_mlp_shape_and_gradient():
    encoder = StateEncoder(state_dim=14, feature_dim=32)
    assert encoder.output_dim == 32
    state = torch.randn(6, 14, requires_grad=True)
    out = encoder(state)
    assert out.shape == (6, 32)
    out.sum().backward()
    assert state.grad.abs().sum() > 0


def test_state_shape_and_dtype_errors():
    encoder = StateEncoder(state_dim=14)
    with pytest.raises(ValueError, match=re.escape("StateEncoder expects (B, 14) state, got (6, 7)")):
        encoder(torch.randn(6, 7))
    with pytest.raises(TypeError, match="expects a torch.Tensor of state, got ndarray"):
        encoder(torch.randn(6, 14).numpy())
    with pytest.raises(ValueError, match="state_dim >= 1"):
        StateEncoder(state_dim=0)
