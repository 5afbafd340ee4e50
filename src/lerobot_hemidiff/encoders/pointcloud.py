"""DP3-style PointNet encoder for point clouds and per-point feature clouds (xyz + K channels)."""

from torch import Tensor, nn

from lerobot_hemidiff.encoders.input_checks import check_input


class PointCloudEncoder(nn.Module):
    """Per-point MLP (Linear + LayerNorm + ReLU per layer), max-pool over points, Linear + LayerNorm.

    This is DP3's `PointNetEncoderXYZ` (Ze et al., 2024). The output does not depend on the order of the points.

    Args:
        in_channels: channels per point (3 for xyz, 6 for xyz + rgb, 3 + K for semantic / DINO point features).
        feature_dim: size of the output feature.
        hidden_dims: widths of the per-point MLP layers.
    """

    def __init__(self, in_channels: int, feature_dim: int = 64, hidden_dims: tuple[int, ...] = (64, 128, 256)):
        super().__init__()
        if not hidden_dims:
            raise ValueError("PointCloudEncoder needs at least one hidden layer, got hidden_dims=()")
        self.in_channels = in_channels
        self.output_dim = feature_dim
        layers: list[nn.Module] = []
        for width_in, width_out in zip((in_channels, *hidden_dims[:-1]), hidden_dims, strict=True):
            layers += [nn.Linear(width_in, width_out), nn.LayerNorm(width_out), nn.ReLU()]
        self.point_mlp = nn.Sequential(*layers)
        self.projection = nn.Sequential(nn.Linear(hidden_dims[-1], feature_dim), nn.LayerNorm(feature_dim))

    def forward(self, points: Tensor) -> Tensor:
        """(B, N, in_channels) -> (B, feature_dim)."""
        check_input("PointCloudEncoder", "points", points, ("B", "N", self.in_channels))
        if points.shape[1] == 0:
            raise ValueError(f"PointCloudEncoder expects at least one point, got {tuple(points.shape)}")
        return self.projection(self.point_mlp(points).amax(dim=1))
