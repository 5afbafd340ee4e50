import re

import pytest
import torch
import torchvision
from torch import nn

from lerobot_hemidiff.encoders import RgbEncoder

# Small images keep the ResNet-18 forward cheap on CPU.
IMAGE_SHAPE = (3, 64, 80)
CROP_SHAPE = (56, 72)  # ResNet-18 layer4 map of 2 x 3
RESNET18_BACKBONE_PARAMS = 11_689_512 - (512 * 1000 + 1000)  # torchvision resnet18 without its fc head


def _images(batch: int = 2, cameras: int = 2) -> torch.Tensor:
    return torch.rand(batch, cameras, *IMAGE_SHAPE)


def test_output_shape_one_encoder_per_camera_and_parameter_count():
    encoder = RgbEncoder(IMAGE_SHAPE, num_cameras=2, crop_shape=CROP_SHAPE)
    out = encoder(_images())
    assert out.shape == (2, 2 * 64)
    assert encoder.output_dim == 128
    assert len(encoder.camera_encoders) == 2
    per_camera = RESNET18_BACKBONE_PARAMS + (512 * 32 + 32) + (64 * 64 + 64)  # + spatial softmax conv + Linear
    assert sum(p.numel() for p in encoder.parameters()) == 2 * per_camera


def test_group_norm_replaces_batch_norm_by_default():
    modules = list(RgbEncoder(IMAGE_SHAPE, num_cameras=1).modules())
    assert any(isinstance(m, nn.GroupNorm) for m in modules)
    assert not any(isinstance(m, nn.BatchNorm2d) for m in modules)


def test_shared_encoder_and_custom_feature_dim():
    encoder = RgbEncoder(IMAGE_SHAPE, num_cameras=3, feature_dim=16, share_camera_encoder=True).eval()
    images = torch.rand(2, 3, *IMAGE_SHAPE)
    out = encoder(images)
    assert out.shape == (2, 48) and encoder.output_dim == 48
    assert len(encoder.camera_encoders) == 1
    # Camera-major layout: the slice of camera c is the shared encoder applied to camera c alone.
    single = encoder.camera_encoders[0](images[:, 1])
    torch.testing.assert_close(out[:, 16:32], single)


def test_separate_encoders_keep_cameras_apart():
    encoder = RgbEncoder(IMAGE_SHAPE, num_cameras=2).eval()
    images = _images()
    changed = images.clone()
    changed[:, 1] = torch.rand_like(changed[:, 1])
    out, out_changed = encoder(images), encoder(changed)
    torch.testing.assert_close(out[:, :64], out_changed[:, :64])
    assert not torch.allclose(out[:, 64:], out_changed[:, 64:])


def test_eval_center_crop_ignores_the_border_and_is_deterministic():
    encoder = RgbEncoder(IMAGE_SHAPE, num_cameras=1, crop_shape=CROP_SHAPE).eval()
    images = torch.rand(2, 1, *IMAGE_SHAPE)
    border_changed = images.clone()
    border_changed[..., :4, :] = 0.0  # rows above the center crop (64 - 56) / 2 = 4
    border_changed[..., :, -4:] = 1.0  # columns right of the center crop
    inside_changed = images.clone()
    inside_changed[..., 10:40, 10:40] = 0.0
    out = encoder(images)
    torch.testing.assert_close(encoder(images), out)
    torch.testing.assert_close(encoder(border_changed), out)
    assert not torch.allclose(encoder(inside_changed), out)


def test_training_crop_is_random_unless_disabled():
    images = torch.rand(2, 1, *IMAGE_SHAPE)
    random_crop = RgbEncoder(IMAGE_SHAPE, num_cameras=1, crop_shape=CROP_SHAPE).train()
    with torch.no_grad():
        outs = [random_crop(images) for _ in range(4)]
    assert any(not torch.allclose(outs[0], o) for o in outs[1:])

    center_only = RgbEncoder(IMAGE_SHAPE, num_cameras=1, crop_shape=CROP_SHAPE, crop_is_random=False).train()
    with torch.no_grad():
        torch.testing.assert_close(center_only(images), center_only(images))


def test_gradient_reaches_every_camera_backbone():
    encoder = RgbEncoder(IMAGE_SHAPE, num_cameras=2, crop_shape=CROP_SHAPE)
    images = _images().requires_grad_(True)
    encoder(images).sum().backward()
    for camera_encoder in encoder.camera_encoders:
        first_conv = camera_encoder.backbone[0]
        assert first_conv.weight.grad is not None and first_conv.weight.grad.abs().sum() > 0
    assert images.grad[:, 0].abs().sum() > 0 and images.grad[:, 1].abs().sum() > 0


def test_input_shape_and_dtype_errors():
    encoder = RgbEncoder(IMAGE_SHAPE, num_cameras=2)
    message = "RgbEncoder expects (B, 2, 3, 64, 80) images, got (2, 3, 3, 64, 80)"
    with pytest.raises(ValueError, match=re.escape(message)):
        encoder(torch.rand(2, 3, *IMAGE_SHAPE))
    with pytest.raises(ValueError, match=re.escape("got (2, 3, 64, 80)")):
        encoder(torch.rand(2, *IMAGE_SHAPE))
    with pytest.raises(TypeError, match="floating-point images, got dtype torch.uint8"):
        encoder(torch.zeros(2, 2, *IMAGE_SHAPE, dtype=torch.uint8))


def test_constructor_errors():
    with pytest.raises(ValueError, match="crop_shape must be"):
        RgbEncoder(IMAGE_SHAPE, num_cameras=1, crop_shape=(80, 40))
    with pytest.raises(ValueError, match="feature map of a \\(32, 32\\) input is 1x1"):
        RgbEncoder(IMAGE_SHAPE, num_cameras=1, crop_shape=(32, 32))
    with pytest.raises(ValueError, match="mutually exclusive.*use_group_norm=False"):
        RgbEncoder(IMAGE_SHAPE, num_cameras=1, pretrained_weights="ResNet18_Weights.IMAGENET1K_V1")
    with pytest.raises(ValueError, match="neither an existing file nor a weights name of resnet18"):
        RgbEncoder(IMAGE_SHAPE, num_cameras=1, pretrained_weights="/no/such/file.pt", use_group_norm=False)


@pytest.fixture
def saved_resnet18(tmp_path):
    """A randomly initialised torchvision resnet18 (with distinct BatchNorm statistics) saved as a state dict."""
    model = torchvision.models.resnet18(weights=None)
    model.bn1.running_mean.uniform_(-1.0, 1.0)
    path = tmp_path / "resnet18.pt"
    torch.save(model.state_dict(), path)
    return model, path


def _assert_backbone_matches(encoder: RgbEncoder, model: nn.Module) -> None:
    expected = nn.Sequential(*list(model.children())[:-2]).state_dict()
    for camera_encoder in encoder.camera_encoders:
        loaded = camera_encoder.backbone.state_dict()
        assert loaded.keys() == expected.keys()
        for key, value in expected.items():
            assert torch.equal(loaded[key], value), key


def test_pretrained_weights_from_a_local_state_dict_file(saved_resnet18):
    model, path = saved_resnet18
    encoder = RgbEncoder(IMAGE_SHAPE, num_cameras=2, pretrained_weights=str(path), use_group_norm=False)
    _assert_backbone_matches(encoder, model)
    assert any(isinstance(m, nn.BatchNorm2d) for m in encoder.modules())
    assert encoder(_images()).shape == (2, 128)


def test_pretrained_weights_from_a_local_safetensors_file_without_fc_head(saved_resnet18, tmp_path):
    from safetensors.torch import save_file

    model, _ = saved_resnet18
    path = tmp_path / "resnet18.safetensors"
    save_file({k: v for k, v in model.state_dict().items() if not k.startswith("fc.")}, path)
    encoder = RgbEncoder(IMAGE_SHAPE, num_cameras=1, pretrained_weights=str(path), use_group_norm=False)
    _assert_backbone_matches(encoder, model)


def test_pretrained_local_file_with_foreign_keys_is_rejected(tmp_path):
    path = tmp_path / "not_resnet.pt"
    torch.save(nn.Linear(3, 4).state_dict(), path)
    with pytest.raises(ValueError, match="pretrained_weights is not a torchvision resnet18 state dict"):
        RgbEncoder(IMAGE_SHAPE, num_cameras=1, pretrained_weights=str(path), use_group_norm=False)


def test_pretrained_torchvision_weights_name_goes_through_torchvision(saved_resnet18, monkeypatch):
    model, path = saved_resnet18
    requested_urls = []

    def fake_download(url, *args, **kwargs):
        requested_urls.append(url)
        return torch.load(path, weights_only=True)

    monkeypatch.setattr(torchvision.models._api, "load_state_dict_from_url", fake_download)
    encoder = RgbEncoder(IMAGE_SHAPE, num_cameras=1, pretrained_weights="ResNet18_Weights.IMAGENET1K_V1",
                         use_group_norm=False)
    assert requested_urls == [torchvision.models.ResNet18_Weights.IMAGENET1K_V1.url]
    _assert_backbone_matches(encoder, model)


def test_resize_shape_resizes_before_the_crop_as_lerobot_diffusion():
    big = torch.rand(2, 1, 3, 128, 160)
    encoder = RgbEncoder((3, 128, 160), num_cameras=1, resize_shape=(64, 80), crop_shape=CROP_SHAPE).eval()
    small = RgbEncoder(IMAGE_SHAPE, num_cameras=1, crop_shape=CROP_SHAPE).eval()
    small.load_state_dict(encoder.state_dict())
    resized = torchvision.transforms.Resize((64, 80))(big[:, 0]).unsqueeze(1)
    torch.testing.assert_close(encoder(big), small(resized))
    assert encoder.camera_encoders[0].pool._in_h * encoder.camera_encoders[0].pool._in_w == 2 * 3
    with pytest.raises(ValueError, match=re.escape("crop_shape must be (H, W) within the resized image (64, 80)")):
        RgbEncoder((3, 128, 160), num_cameras=1, resize_shape=(64, 80), crop_shape=(100, 100))
    with pytest.raises(ValueError, match=re.escape("resize_shape must be (H, W) with H, W >= 1, got (0, 80)")):
        RgbEncoder((3, 128, 160), num_cameras=1, resize_shape=(0, 80))
