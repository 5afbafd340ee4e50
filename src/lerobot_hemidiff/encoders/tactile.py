"""Small CNN over the finger tactile pads."""

import math

from torch import Tensor, nn

from lerobot_hemidiff.encoders.input_checks import check_input


class TactileEncoder(nn.Module):
    """Conv(3x3, stride 2) + GroupNorm + ReLU blocks, global average pool, Linear.

    Args:
        pad_shape: (H, W, pads) of one observation, channels last as in the dataset (`observation.tactile`).
        feature_dim: size of the output feature.
        channels: output channels of the conv blocks; each block halves H and W.
    """

    def __init__(
        self,
        pad_shape: tuple[int, int, int] = (16, 16, 4),
        feature_dim: int = 64,
        channels: tuple[int, ...] = (16, 32),
    ):
        super().__init__()
        if not channels:
            raise ValueError("TactileEncoder needs at least one conv block, got channels=()")
        self.pad_shape = tuple(pad_shape)
        self.output_dim = feature_dim
        layers: list[nn.Module] = []
        for ch_in, ch_out in zip((pad_shape[-1], *channels[:-1]), channels, strict=True):
            layers += [
                nn.Conv2d(ch_in, ch_out, kernel_size=3, stride=2, padding=1),
                # Up to 8 groups, always a divisor of the channel count.
                nn.GroupNorm(math.gcd(8, ch_out), ch_out),
                nn.ReLU(),
            ]
        self.conv = nn.Sequential(*layers, nn.AdaptiveAvgPool2d(1), nn.Flatten())
        self.out = nn.Linear(channels[-1], feature_dim)

    def forward(self, tactile: Tensor) -> Tensor:
        """(B, H, W, pads) channels last -> (B, feature_dim)."""
        check_input("TactileEncoder", "tactile pads", tactile, ("B", *self.pad_shape))
        return self.out(self.conv(tactile.permute(0, 3, 1, 2)))
