"""Multi-camera RGB encoder: LeRobot's Diffusion Policy ResNet + spatial-softmax encoder, one per camera."""

from pathlib import Path
from types import SimpleNamespace

import torch
import torchvision
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.policies.diffusion.modeling_diffusion import DiffusionRgbEncoder
from torch import Tensor, nn

from lerobot_hemidiff.encoders.input_checks import check_input


def _pretrained_backbone_state_dict(backbone: str, pretrained_weights: str) -> dict[str, Tensor]:
    """State dict for `DiffusionRgbEncoder.backbone` from a torchvision `backbone` state dict (with or without its
    `fc.*` head) in a local file, or from a torchvision weights name (downloads)."""
    path = Path(pretrained_weights)
    if path.is_file():
        if path.suffix == ".safetensors":
            from safetensors.torch import load_file

            state_dict = load_file(path)
        else:
            state_dict = torch.load(path, map_location="cpu", weights_only=True)
    else:
        weights_enum = torchvision.models.get_model_weights(backbone)
        try:
            weights = weights_enum.verify(pretrained_weights)
        except KeyError:
            raise ValueError(
                f"RgbEncoder pretrained_weights={pretrained_weights!r} is neither an existing file nor a weights "
                f"name of {backbone} (one of {[w.name for w in weights_enum]} or 'DEFAULT')"
            ) from None
        state_dict = weights.get_state_dict(progress=False, check_hash=True)
    reference = getattr(torchvision.models, backbone)(weights=None)
    missing, unexpected = reference.load_state_dict(state_dict, strict=False)
    missing = [k for k in missing if not k.startswith("fc.")]
    if missing or unexpected:
        raise ValueError(
            f"RgbEncoder pretrained_weights is not a torchvision {backbone} state dict: missing keys {missing[:5]}, "
            f"unexpected keys {unexpected[:5]}"
        )
    # DiffusionRgbEncoder keeps children()[:-2] of the torchvision model as an nn.Sequential.
    return nn.Sequential(*list(reference.children())[:-2]).state_dict()


class RgbEncoder(nn.Module):
    """Encodes (B, num_cameras, C, H, W) images to (B, num_cameras * feature_dim) features.

    Each camera goes through `lerobot.policies.diffusion.modeling_diffusion.DiffusionRgbEncoder`: an optional resize
    (torchvision `Resize`, as LeRobot diffusion's `resize_shape`), random crop in training mode and center crop in
    eval mode, a torchvision ResNet without its pooling/fc head (BatchNorm
    replaced by GroupNorm when `use_group_norm`), spatial softmax keypoints, Linear + ReLU. The crop location is
    drawn once per forward call and shared by the batch (LeRobot's behaviour). Features are concatenated in
    camera order.

    Pretrained weights and GroupNorm are mutually exclusive (swapping BatchNorm for GroupNorm would discard the
    pretrained normalisation statistics): asking for both raises ValueError, so pretrained weights need
    `use_group_norm=False`.

    Args:
        image_shape: (C, H, W) of every camera's image.
        num_cameras: number of cameras stacked in dim 1 of the input.
        feature_dim: output size per camera (the Linear after the spatial softmax).
        resize_shape: (H, W) every image is resized to before the crop; None keeps `image_shape`.
        crop_shape: (H, W) of the crop, within the (resized) image; None disables cropping.
        crop_is_random: random crop in training mode (center crop at eval either way); False always center-crops.
        backbone: torchvision model builder name, e.g. "resnet18".
        pretrained_weights: None (trained from scratch), a local state-dict file of the torchvision backbone
            (`.pt`/`.pth` via torch.load, or `.safetensors`), or a torchvision weights name such as
            "ResNet18_Weights.IMAGENET1K_V1" (downloads when online).
        use_group_norm: replace the backbone's BatchNorm layers by GroupNorm (16 channels per group).
        spatial_softmax_num_keypoints: keypoints of the spatial softmax (its output has twice as many values).
        share_camera_encoder: one encoder for all cameras instead of one per camera.
    """

    def __init__(
        self,
        image_shape: tuple[int, int, int],
        num_cameras: int,
        feature_dim: int = 64,
        resize_shape: tuple[int, int] | None = None,
        crop_shape: tuple[int, int] | None = None,
        crop_is_random: bool = True,
        backbone: str = "resnet18",
        pretrained_weights: str | None = None,
        use_group_norm: bool = True,
        spatial_softmax_num_keypoints: int = 32,
        share_camera_encoder: bool = False,
    ):
        super().__init__()
        if len(image_shape) != 3:
            raise ValueError(f"RgbEncoder expects image_shape (C, H, W), got {tuple(image_shape)}")
        if num_cameras < 1:
            raise ValueError(f"RgbEncoder needs num_cameras >= 1, got {num_cameras}")
        if resize_shape is not None and (len(resize_shape) != 2 or min(resize_shape) < 1):
            raise ValueError(f"RgbEncoder resize_shape must be (H, W) with H, W >= 1, got {resize_shape}")
        encoded_hw = tuple(resize_shape) if resize_shape is not None else tuple(image_shape[1:])
        if crop_shape is not None and (
            len(crop_shape) != 2 or crop_shape[0] > encoded_hw[0] or crop_shape[1] > encoded_hw[1]
        ):
            raise ValueError(
                f"RgbEncoder crop_shape must be (H, W) within the {'resized ' if resize_shape else ''}image "
                f"{encoded_hw}, got {crop_shape}"
            )
        if pretrained_weights is not None and use_group_norm:
            raise ValueError(
                "RgbEncoder: pretrained_weights and use_group_norm=True are mutually exclusive (GroupNorm would "
                "replace the pretrained BatchNorm layers); pass use_group_norm=False to use pretrained weights"
            )
        # Loaded after DiffusionRgbEncoder is built: its shape dry run in training mode would otherwise shift the
        # pretrained BatchNorm running statistics.
        backbone_state = (
            None if pretrained_weights is None else _pretrained_backbone_state_dict(backbone, pretrained_weights)
        )

        self.image_shape = tuple(image_shape)
        self.num_cameras = num_cameras
        self.feature_dim = feature_dim
        self.output_dim = num_cameras * feature_dim
        # The attributes DiffusionRgbEncoder reads from a DiffusionConfig.
        lerobot_config = SimpleNamespace(
            resize_shape=None if resize_shape is None else tuple(resize_shape),
            crop_shape=None if crop_shape is None else tuple(crop_shape),
            crop_is_random=crop_is_random,
            vision_backbone=backbone,
            pretrained_backbone_weights=None,
            use_group_norm=use_group_norm,
            image_features={"image": PolicyFeature(type=FeatureType.VISUAL, shape=self.image_shape)},
            spatial_softmax_num_keypoints=spatial_softmax_num_keypoints,
        )
        self.camera_encoders = nn.ModuleList()
        for _ in range(1 if share_camera_encoder else num_cameras):
            encoder = DiffusionRgbEncoder(lerobot_config)
            if encoder.pool._in_h * encoder.pool._in_w == 1:
                raise ValueError(
                    f"RgbEncoder: the {backbone} feature map of a {lerobot_config.crop_shape or encoded_hw}"
                    " input is 1x1, so the spatial-softmax keypoints would not depend on the image; use images"
                    " (or crops) larger than 32 pixels per side"
                )
            if backbone_state is not None:
                encoder.backbone.load_state_dict(backbone_state)
            if feature_dim != encoder.feature_dim:
                encoder.out = nn.Linear(2 * spatial_softmax_num_keypoints, feature_dim)
                encoder.feature_dim = feature_dim
            self.camera_encoders.append(encoder)

    def forward(self, images: Tensor) -> Tensor:
        """(B, num_cameras, C, H, W) -> (B, num_cameras * feature_dim)."""
        check_input("RgbEncoder", "images", images, ("B", self.num_cameras, *self.image_shape))
        if len(self.camera_encoders) == 1:
            features = self.camera_encoders[0](images.flatten(0, 1))
            return features.reshape(images.shape[0], self.output_dim)
        return torch.cat([enc(images[:, i]) for i, enc in enumerate(self.camera_encoders)], dim=-1)
