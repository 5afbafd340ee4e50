"""Modality encoders of the HemiDiff experts: one observation step of one modality -> a flat feature vector."""

from lerobot_hemidiff.encoders.point_sampling import PointSampler
from lerobot_hemidiff.encoders.pointcloud import PointCloudEncoder
from lerobot_hemidiff.encoders.rgb import RgbEncoder
from lerobot_hemidiff.encoders.tactile import TactileEncoder

__all__ = ["PointCloudEncoder", "PointSampler", "RgbEncoder", "TactileEncoder"]
