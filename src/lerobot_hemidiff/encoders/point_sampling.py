"""The input stage of the DP3-style point-cloud encoder: workspace crop, farthest-point sampling, channel choice and
training-time augmentation, batched in torch.

The policy receives point clouds normalised by LeRobot's processor. `PointSampler` maps xyz back to the dataset's
units (metres) with the processor's own affine map (`set_xyz_to_metres`), so that the crop box, the sampling
distances and the augmentation are metric and identical in training and evaluation. The rules:

- Crop: a point is kept when its xyz lies in the box (min xyz, max xyz), bounds included.
- Sampling: `num_points` points by farthest-point sampling (FPS) over the kept points, in metres. The first point is
  the kept point farthest from their centroid, so the selection is deterministic and does not depend on the points'
  order (up to exact ties in distance). With `num_points` None (the output keeps the input's size N) or >= N, every
  kept point is used instead, in input order: the same set of points FPS would choose, without its cost.
- Fewer kept (distinct) points k than output points: the k points, then the same k again in their order (output
  point i is point i mod k); the max-pooled feature is that of the k points alone.
- No point in the box: the output cloud is all zeros and `has_points` is False for it (the expert then reads its
  modality as missing).
- Output channels: xyz mapped from the box to [-1, 1] with a crop (the kept points span the box, whereas the
  dataset statistics describe the uncropped clouds), else back to the processor's units; then, unless `xyz_only`,
  the further channels (colour or semantic features) as the processor normalised them.
- Augmentation, in training mode only: `dropout` removes that fraction of the kept points before sampling (never
  all of a cloud's); after sampling, one uniform translation in [-translation, translation] metres per axis moves
  all points of a sample's `window` consecutive clouds (its observation steps), and Gaussian noise of std
  `jitter_std` metres moves each point.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

Box = tuple[tuple[float, float, float], tuple[float, float, float]]
"""An axis-aligned box: (min xyz, max xyz)."""


def in_box(xyz: Tensor, box: Tensor) -> Tensor:
    """(..., N) bool: whether each point of `xyz` (..., N, 3) lies in `box` (2, 3) = (min xyz, max xyz), bounds
    included (a non-finite point never does)."""
    return ((xyz >= box[0]) & (xyz <= box[1])).all(dim=-1)


def farthest_point_sample(xyz: Tensor, valid: Tensor, count: int) -> tuple[Tensor, Tensor]:
    """Farthest-point sampling of `count` points among the `valid` (B, N) points of each cloud `xyz` (B, N, 3).

    Returns the indices (B, count) in the order chosen, and the number of distinct points among them (B,): once
    every valid point has been chosen (or all the rest are copies of chosen ones), the later indices are arbitrary
    valid points and should be replaced (`repeat_to_fill`). A cloud without a valid point has 0 distinct points.
    """
    batch, size, _ = xyz.shape
    weight = valid.to(xyz.dtype).unsqueeze(-1)
    centroid = (xyz * weight).sum(dim=1, keepdim=True) / weight.sum(dim=1, keepdim=True).clamp_min(1.0)
    current = ((xyz - centroid) ** 2).sum(dim=-1).masked_fill(~valid, -1.0).argmax(dim=1)
    # Squared distance of every point to the chosen set; -1 keeps invalid points from ever being chosen.
    nearest = torch.full((batch, size), float("inf"), dtype=xyz.dtype, device=xyz.device).masked_fill(~valid, -1.0)
    chosen = torch.empty(batch, count, dtype=torch.long, device=xyz.device)
    distinct = valid.any(dim=1).long()
    coordinates = xyz.transpose(1, 2).contiguous()  # (B, 3, N): each sweep below reads contiguous memory
    for i in range(count):
        chosen[:, i] = current
        centre = coordinates.gather(2, current.view(batch, 1, 1).expand(batch, 3, 1))
        torch.minimum(nearest, (coordinates - centre).square_().sum(dim=1), out=nearest)
        farthest, current = nearest.max(dim=1)
        if i + 1 < count:
            distinct += farthest > 0
    return chosen, distinct


def repeat_to_fill(order: Tensor, count: Tensor) -> Tensor:
    """`order` (B, M) with every position i >= count[b] replaced by order[b, i mod count[b]] (unchanged where
    count[b] is 0)."""
    position = torch.arange(order.shape[1], device=order.device)
    source = torch.where(position < count[:, None], position, position % count.clamp_min(1)[:, None])
    return order.gather(1, source)


class PointSampler(nn.Module):
    """Crop, sample, choose channels and augment point clouds (B, N, in_channels) -> (B, M, out_channels) (module doc).

    Args:
        in_channels: channels per input point (xyz first).
        xyz_only: keep xyz only (DP3's default) instead of every channel.
        num_points: M, points kept by farthest-point sampling; None = M = N, every kept point.
        workspace_box: crop box (min xyz, max xyz) in the dataset's units (metres); None = no crop.
        jitter_std: training only, std of the per-point Gaussian noise on xyz, metres.
        translation: training only, bound of the per-sample uniform translation per axis, metres.
        dropout: training only, fraction of the kept points removed at random before sampling, in [0, 1).
        window: consecutive clouds of one sample that share a translation (its observation steps).
        name: what the clouds are (the observation key), for error messages.
        points: N, the input clouds' point count (the size of the xyz-to-metres map, which may differ per point
            index when the dataset's statistics do).
    """

    def __init__(
        self,
        in_channels: int,
        xyz_only: bool = False,
        num_points: int | None = None,
        workspace_box: Box | None = None,
        jitter_std: float = 0.0,
        translation: float = 0.0,
        dropout: float = 0.0,
        window: int = 1,
        name: str = "points",
        points: int = 1,
    ):
        super().__init__()
        if in_channels < 3:
            raise ValueError(f"PointSampler needs xyz first in every point, got in_channels={in_channels}")
        self.in_channels = in_channels
        self.out_channels = 3 if xyz_only else in_channels
        self.num_points = num_points
        self.jitter_std, self.translation, self.dropout, self.window = jitter_std, translation, dropout, window
        self.name = name
        self.crops = workspace_box is not None
        self.metric = self.crops or num_points is not None or jitter_std > 0 or translation > 0
        """Whether xyz is needed in metres (crop, FPS distances, augmentation in metres)."""
        self.selects = self.metric or dropout > 0
        """Whether points are selected or moved at all (else the sampler only chooses channels)."""
        if self.crops:
            # From the config, not the checkpoint: a non-persistent buffer that only follows the module's device.
            self.register_buffer("box", torch.tensor(workspace_box, dtype=torch.float32), persistent=False)
        if self.metric:
            # Rows: scale, offset; xyz in metres = normalised xyz * scale + offset. NaN until set or loaded.
            self.register_buffer("xyz_to_metres", torch.full((2, points, 3), float("nan")))

    def set_xyz_to_metres(self, scale: Tensor, offset: Tensor) -> None:
        """Set the map from the processor's normalised xyz to metres: xyz * scale + offset, each (3,) or (N, 3)."""
        if not bool((scale > 0).all()):
            raise ValueError(f"{self.name!r}: the normalisation of xyz must scale every axis by > 0 to map it back to "
                             f"metres, got scale {scale.tolist()}: widen the statistics' range "
                             "(normalization_min_range / normalization_min_std > 0).")
        scale, offset = torch.broadcast_tensors(scale.reshape(-1, 3), offset.reshape(-1, 3))
        self.xyz_to_metres.copy_(torch.stack([scale, offset]).expand_as(self.xyz_to_metres))

    def _metres_map(self) -> Tensor:
        if bool(torch.isnan(self.xyz_to_metres).any()):
            raise ValueError(
                f"{self.name!r}: the expert crops, farthest-point samples or augments this point cloud in the "
                "dataset's units, but the policy holds no normalisation statistics for it: build the policy with the "
                "dataset's statistics (`dataset_stats`, as lerobot-train does) or load a trained checkpoint."
            )
        return self.xyz_to_metres

    def has_points(self, points: Tensor) -> Tensor:
        """(...) bool: whether each cloud (..., N, in_channels) keeps a point after the crop (always True without)."""
        if not self.crops:
            return torch.ones(points.shape[:-2], dtype=torch.bool, device=points.device)
        scale, offset = self._metres_map()
        return in_box(points[..., :3] * scale + offset, self.box).any(dim=-1)

    def forward(self, points: Tensor) -> Tensor:
        if not self.selects:
            return points[..., : self.out_channels]
        xyz = points[..., :3]
        if self.metric:
            scale, offset = self._metres_map()
            xyz = xyz * scale + offset
        valid = in_box(xyz, self.box) if self.crops else torch.ones(xyz.shape[:2], dtype=torch.bool, device=xyz.device)
        if self.training and self.dropout > 0:
            kept = valid & (torch.rand(valid.shape, device=valid.device) >= self.dropout)
            valid = torch.where(kept.any(dim=1, keepdim=True), kept, valid)
        size = self.num_points or points.shape[1]
        if size >= points.shape[1]:  # every kept point (FPS would choose each distinct one, in another order)
            order = torch.argsort((~valid).to(torch.uint8), dim=1, stable=True).repeat(1, -(-size // points.shape[1]))
            order, count = order[:, :size], valid.sum(dim=1)
        else:
            order, count = farthest_point_sample(xyz, valid, size)
        index = repeat_to_fill(order, count).unsqueeze(-1)

        def pick(values: Tensor) -> Tensor:
            """The sampled points' rows of `values` (B, N, c) -> (B, M, c)."""
            return values.gather(1, index.expand(-1, -1, values.shape[-1]))

        xyz = pick(xyz)
        if self.training:
            xyz = self._augment(xyz)
        if self.crops:
            low, high = self.box
            xyz = 2 * (xyz - low) / (high - low) - 1
        elif self.metric:
            input_shape = (*points.shape[:-1], 3)
            xyz = (xyz - pick(offset.expand(input_shape))) / pick(scale.expand(input_shape))
        rest = pick(points[..., 3 : self.out_channels])
        return torch.cat([xyz, rest], dim=-1).masked_fill((count == 0)[:, None, None], 0.0)

    def _augment(self, xyz: Tensor) -> Tensor:
        """Training-time translation (per sample, shared by its `window` clouds) and jitter (per point), metres."""
        if self.translation > 0:
            clouds = xyz.shape[0]
            if clouds % self.window:
                raise ValueError(f"{self.name!r}: {clouds} clouds are not whole windows of {self.window} observation "
                                 "steps, so a sample's translation cannot be shared by its steps.")
            shift = (torch.rand(clouds // self.window, 1, 3, device=xyz.device) * 2 - 1) * self.translation
            xyz = xyz + shift.repeat_interleave(self.window, dim=0)
        if self.jitter_std > 0:
            xyz = xyz + torch.randn_like(xyz) * self.jitter_std
        return xyz
