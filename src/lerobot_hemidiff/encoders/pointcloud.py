"""DP3-style PointNet encoder for point clouds and per-point feature clouds (xyz + K channels)."""

from torch import Tensor, nn

from lerobot_hemidiff.encoders.input_checks import check_input
from lerobot_hemidiff.encoders.point_sampling import PointSampler


class PointCloudEncoder(nn.Module):
    """Input sampling, per-point MLP (Linear + LayerNorm + ReLU per layer), max-pool over points, Linear + LayerNorm.

    This is DP3's `PointNetEncoderXYZ` (Ze et al., 2024) after a `PointSampler` (workspace crop, farthest-point
    sampling, xyz or every channel, training-time augmentation; by default it passes the cloud through unchanged).
    The output does not depend on the order of the points.

    Args:
        in_channels: channels per input point (3 for xyz, 6 for xyz + rgb, 3 + K for semantic / DINO point features).
        feature_dim: size of the output feature.
        hidden_dims: widths of the per-point MLP layers.
        sampler: the input stage, reading `in_channels` channels; None = every point and channel as given.
    """

    def __init__(
        self,
        in_channels: int,
        feature_dim: int = 64,
        hidden_dims: tuple[int, ...] = (64, 128, 256),
        sampler: PointSampler | None = None,
    ):
        super().__init__()
        if not hidden_dims:
            raise ValueError("PointCloudEncoder needs at least one hidden layer, got hidden_dims=()")
        self.sampler = sampler if sampler is not None else PointSampler(in_channels)
        if self.sampler.in_channels != in_channels:
            raise ValueError(f"PointCloudEncoder reads {in_channels} channels per point but its sampler reads "
                             f"{self.sampler.in_channels}")
        self.in_channels = in_channels
        self.output_dim = feature_dim
        layers: list[nn.Module] = []
        for width_in, width_out in zip((self.sampler.out_channels, *hidden_dims[:-1]), hidden_dims, strict=True):
            layers += [nn.Linear(width_in, width_out), nn.LayerNorm(width_out), nn.ReLU()]
        self.point_mlp = nn.Sequential(*layers)
        self.projection = nn.Sequential(nn.Linear(hidden_dims[-1], feature_dim), nn.LayerNorm(feature_dim))

    def forward(self, points: Tensor) -> Tensor:
        """(B, N, in_channels) -> (B, feature_dim)."""
        check_input("PointCloudEncoder", "points", points, ("B", "N", self.in_channels))
        if points.shape[1] == 0:
            raise ValueError(f"PointCloudEncoder expects at least one point, got {tuple(points.shape)}")
        return self.projection(self.point_mlp(self.sampler(points)).amax(dim=1))
