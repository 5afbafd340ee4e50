"""DINOv2 point features: each camera's patch features sampled at each point's pixel, fused across cameras and
reduced to C channels by a PCA fitted on the demonstrations -> ``observation.semantic`` (N, 3 + C).

Per frame (:meth:`DinoFeatures.point_features`):

1. Every camera's uint8 RGB image (H, W) is resized (bilinear) to the DINO input size (the image size rounded to
   the nearest multiple of the patch size unless given), ImageNet-normalised and run through ``Dinov2Model`` (all
   cameras in one batch); the patch tokens of ``last_hidden_state`` (after the final layer norm, CLS dropped) form
   a (D, h, w) grid covering the whole image.
2. A world point goes to the camera frame with the world-from-camera pose T (OpenCV axes: x right, y down, z
   forward) and to pixel (u, v) = K (x/z, y/z, 1), pixel centres at integer coordinates (RealSense's and
   ``gym_bimanual.sensors.pointcloud.camera_intrinsics``' convention).
3. The grid is sampled bilinearly with ``torch.nn.functional.grid_sample(align_corners=False)``: the grid spans
   the image's outer edges, so the normalised coordinate is ``2 (u + 0.5) / W - 1`` (and likewise v), patch j's
   centre lies at ``2 (j + 0.5) / w - 1``, and ``padding_mode="border"`` repeats the outer patches over the
   outermost half patch.
4. A camera counts for a point where the point is in front of it, inside its image and visible: the camera's
   depth at the nearest pixel is within ``VISIBILITY_TOLERANCE`` of the point's z. The point's feature is the mean
   over those cameras (zeros where none sees it).
5. :class:`Projection`: ``(f - mean) @ components``, the top-C principal directions of point features from the
   demonstrations, stored beside the dataset's ``meta/info.json`` (``PROJECTION_FILE``) with the fingerprint of
   the weights it was fitted with, so evaluation can only pair it with the same weights
   (:class:`DinoMismatchError`).

``transformers`` is the optional extra ``dino``; weights are a local directory or a Hugging Face hub id, read
from the local cache only unless a download is allowed.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
import torch.nn.functional as F

PROJECTION_FILE = "meta/dino_projection.safetensors"
"""The fitted projection inside a dataset root."""
PROJECTION_FORMAT = "hemidiff-dino-projection/1"
DEFAULT_CHANNELS = 3
"""C, the channels kept per point (DINO-PCA-sized, as the segmentation stand-in ``semantic``)."""
FIT_SEEDS = 10
"""Demonstration seeds whose first frame the projection is fitted on (10 frames x N points)."""
VISIBILITY_TOLERANCE = (0.01, 0.02)
"""A camera sees a point when |depth - z| <= 1 cm + 2% of z (depth-sensor noise; MuJoCo's depth is exact)."""
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


class DinoMismatchError(ValueError):
    """A projection is paired with other weights, image size or cameras than it was fitted with."""


@dataclass(frozen=True)
class CameraView:
    """One RGB-D frame and where it was taken from."""

    rgb: np.ndarray
    """uint8 (H, W, 3)."""
    depth: np.ndarray
    """float (H, W) z-depth in metres, aligned to ``rgb`` (0 or far where nothing was measured)."""
    intrinsics: np.ndarray
    """K (3, 3), OpenCV convention, pixel centres at integer coordinates."""
    pose: np.ndarray
    """World-from-camera (4, 4) in OpenCV axes."""


# ------------------------------------------------------------------------------------------------- weights
def load_model(weights: str, allow_download: bool = False):
    """``Dinov2Model`` from a local directory or hub id, eval mode; offline unless ``allow_download``."""
    try:
        from transformers import Dinov2Model
    except ImportError as error:
        raise ImportError(
            "the dino feature source needs transformers: pip install 'lerobot_policy_hemidiff[dino]'"
        ) from error
    local = Path(weights).expanduser()
    if local.exists():
        if not (local / "config.json").is_file():
            raise FileNotFoundError(f"DINO weights {str(local)!r}: no config.json in that directory")
        return Dinov2Model.from_pretrained(str(local), local_files_only=True).eval()
    try:
        return Dinov2Model.from_pretrained(weights, local_files_only=not allow_download).eval()
    except OSError as error:
        hint = (
            ""
            if allow_download
            else " (downloads are off: allow them with --dino-allow-download / dino_allow_download=true)"
        )
        raise FileNotFoundError(
            f"DINO weights {weights!r}: neither a local directory nor in the Hugging Face cache{hint}"
        ) from error


def weights_fingerprint(model: torch.nn.Module) -> str:
    """SHA-256 of the model's architecture (its config, names and versions left out) and every tensor's bytes."""
    config = model.config.to_dict()
    for key in (
        "_name_or_path",
        "transformers_version",
        "torch_dtype",
        "dtype",
        "_attn_implementation_autoset",
    ):
        config.pop(key, None)
    digest = hashlib.sha256(json.dumps(config, sort_keys=True, default=str).encode())
    for name, tensor in sorted(model.state_dict().items()):
        digest.update(f"{name}:{tuple(tensor.shape)}:{tensor.dtype}".encode())
        digest.update(tensor.detach().cpu().contiguous().view(torch.uint8).numpy().tobytes())
    return digest.hexdigest()


def patch_aligned(image_size: Sequence[int], patch: int) -> tuple[int, int]:
    """The image (H, W) rounded to the nearest multiple of ``patch`` (at least one patch)."""
    return tuple(max(patch, patch * round(s / patch)) for s in image_size)


# ------------------------------------------------------------------------------------------------- features
def pixels_of(xyz: np.ndarray, view: CameraView) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates (M, 2) as (u, v) and camera z (M,) of world points (M, 3) in ``view``."""
    pose = np.asarray(view.pose, dtype=np.float64)
    local = (np.asarray(xyz, dtype=np.float64) - pose[:3, 3]) @ pose[:3, :3]
    z = local[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = (local[:, :2] / z[:, None]) @ np.asarray(view.intrinsics)[:2, :2].T + np.asarray(view.intrinsics)[:2, 2]
    return uv, z


def sample_grid(grid: torch.Tensor, uv: np.ndarray, image_size: Sequence[int]) -> torch.Tensor:
    """Bilinear samples (M, D) of a (D, h, w) patch grid spanning an (H, W) image at pixels ``uv`` (M, 2)."""
    height, width = image_size
    uv = torch.as_tensor(uv, dtype=grid.dtype)
    norm = torch.stack([2 * (uv[:, 0] + 0.5) / width - 1, 2 * (uv[:, 1] + 0.5) / height - 1], dim=-1)
    sampled = F.grid_sample(
        grid[None],
        norm[None, None],
        mode="bilinear",
        padding_mode="border",
        align_corners=False,
    )
    return sampled[0, :, 0].T


def visible(uv: np.ndarray, z: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """Boolean (M,): in front of the camera, inside the image and within ``VISIBILITY_TOLERANCE`` of its depth."""
    height, width = depth.shape
    finite = np.isfinite(uv).all(axis=1) & (z > 0)
    col = np.round(np.where(finite, uv[:, 0], -1)).astype(np.int64)
    row = np.round(np.where(finite, uv[:, 1], -1)).astype(np.int64)
    inside = finite & (col >= 0) & (col < width) & (row >= 0) & (row < height)
    measured = np.zeros(len(z))
    measured[inside] = depth[row[inside], col[inside]]
    absolute, relative = VISIBILITY_TOLERANCE
    return inside & (np.abs(measured - z) <= absolute + relative * z)


class DinoFeatures:
    """A ``Dinov2Model`` and the lifting of its patch features onto points (module doc, steps 1-4)."""

    def __init__(self, model, weights: str, input_size: Sequence[int] | None = None):
        self.model = model.eval()
        self.weights = weights
        """The weights as given (a directory or hub id)."""
        self.patch = int(model.config.patch_size)
        self.input_size = None if input_size is None else tuple(int(s) for s in input_size)
        if self.input_size is not None and any(s % self.patch for s in self.input_size):
            raise ValueError(f"DINO input size {self.input_size} must be a multiple of the patch size {self.patch}")
        self.dim = int(model.config.hidden_size)
        self.fingerprint = weights_fingerprint(model)
        self.seconds = 0.0
        """Time spent in the network so far (all cameras)."""
        self.camera_frames = 0
        """Camera images run through the network so far."""

    @classmethod
    def load(
        cls,
        weights: str,
        allow_download: bool = False,
        input_size: Sequence[int] | None = None,
    ) -> DinoFeatures:
        return cls(load_model(weights, allow_download), weights, input_size)

    def input_size_for(self, image_size: Sequence[int]) -> tuple[int, int]:
        """The network's input (H, W) for camera images of ``image_size``."""
        return self.input_size or patch_aligned(image_size, self.patch)

    @torch.no_grad()
    def patch_grids(self, images: np.ndarray) -> torch.Tensor:
        """(B, D, h, w) float32 patch features of uint8 images (B, H, W, 3)."""
        start = time.perf_counter()
        x = torch.as_tensor(np.ascontiguousarray(images)).permute(0, 3, 1, 2).float() / 255
        size = self.input_size_for(images.shape[1:3])
        x = F.interpolate(x, size=size, mode="bilinear", align_corners=False)
        x = (x - torch.tensor(IMAGENET_MEAN)[:, None, None]) / torch.tensor(IMAGENET_STD)[:, None, None]
        tokens = self.model(pixel_values=x).last_hidden_state[:, 1:]
        h, w = size[0] // self.patch, size[1] // self.patch
        grids = tokens.reshape(len(images), h, w, self.dim).permute(0, 3, 1, 2).float()
        self.seconds += time.perf_counter() - start
        self.camera_frames += len(images)
        return grids

    def point_features(self, xyz: np.ndarray, views: Sequence[CameraView]) -> np.ndarray:
        """(N, D) float32: each point's patch feature averaged over the cameras that see it (zeros if none)."""
        grids = self.patch_grids(np.stack([v.rgb for v in views]))
        total = torch.zeros(len(xyz), self.dim)
        count = torch.zeros(len(xyz), 1)
        for grid, view in zip(grids, views, strict=True):
            uv, z = pixels_of(xyz, view)
            seen = torch.as_tensor(visible(uv, z, view.depth))
            if seen.any():
                total[seen] += sample_grid(grid, uv[seen.numpy()], view.rgb.shape[:2])
                count[seen] += 1
        return (total / count.clamp(min=1)).numpy()


# ------------------------------------------------------------------------------------------------- projection
@dataclass(frozen=True)
class Projection:
    """``(f - mean) @ components``: D-dim point features -> C channels, and what they were fitted with."""

    mean: np.ndarray
    """(D,) float32."""
    components: np.ndarray
    """(D, C) float32, orthonormal columns."""
    weights: str
    """The weights as given when fitting (the default weights at evaluation)."""
    weights_sha256: str
    """:func:`weights_fingerprint` of those weights."""
    image_size: tuple[int, int]
    """Camera image (H, W) the features were computed on."""
    input_size: tuple[int, int]
    """The network's input (H, W)."""
    cameras: tuple[str, ...]
    """Cameras fused."""

    @property
    def channels(self) -> int:
        return int(self.components.shape[1])

    @property
    def sha256(self) -> str:
        """Fingerprint of the projection matrix and mean (logged with every use)."""
        return hashlib.sha256(self.mean.tobytes() + self.components.tobytes()).hexdigest()

    @classmethod
    def fit(
        cls,
        features: np.ndarray,
        channels: int,
        dino: DinoFeatures,
        image_size,
        cameras,
    ) -> Projection:
        """PCA of ``features`` (M, D): the mean and the top-``channels`` right singular vectors of the centred
        features, each signed so that its largest-magnitude entry is positive (deterministic)."""
        x = torch.as_tensor(np.asarray(features, dtype=np.float64))
        if x.ndim != 2 or len(x) < channels or not 0 < channels <= x.shape[1]:
            raise ValueError(f"cannot fit {channels} PCA channels on features of shape {tuple(x.shape)}")
        mean = x.mean(dim=0)
        _, _, vh = torch.linalg.svd(x - mean, full_matrices=False)
        components = vh[:channels].T
        signs = torch.sign(components.gather(0, components.abs().argmax(dim=0, keepdim=True)))
        return cls(
            mean=mean.float().numpy(),
            components=(components * signs).float().numpy(),
            weights=dino.weights,
            weights_sha256=dino.fingerprint,
            image_size=tuple(int(s) for s in image_size),
            input_size=dino.input_size_for(image_size),
            cameras=tuple(cameras),
        )

    def __call__(self, features: np.ndarray) -> np.ndarray:
        """(N, C) float32 channels of point features (N, D)."""
        return ((features - self.mean) @ self.components).astype(np.float32)

    def save(self, path: str | Path) -> None:
        from safetensors.numpy import save_file

        meta = {
            "format": PROJECTION_FORMAT,
            "weights": self.weights,
            "weights_sha256": self.weights_sha256,
            "image_size": json.dumps(list(self.image_size)),
            "input_size": json.dumps(list(self.input_size)),
            "cameras": json.dumps(list(self.cameras)),
        }
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        save_file({"mean": self.mean, "components": self.components}, str(tmp), metadata=meta)
        tmp.replace(path)

    @classmethod
    def load(cls, path: str | Path) -> Projection:
        """The projection at ``path``: a projection file or a dataset root holding ``PROJECTION_FILE``."""
        from safetensors import safe_open

        path = resolve_projection(path)
        try:
            with safe_open(str(path), framework="numpy") as f:
                meta = f.metadata() or {}
                if meta.get("format") != PROJECTION_FORMAT:
                    raise ValueError(f"format {meta.get('format')!r}, expected {PROJECTION_FORMAT!r}")
                mean, components = f.get_tensor("mean"), f.get_tensor("components")
                projection = cls(
                    mean=mean,
                    components=components,
                    weights=meta["weights"],
                    weights_sha256=meta["weights_sha256"],
                    image_size=tuple(json.loads(meta["image_size"])),
                    input_size=tuple(json.loads(meta["input_size"])),
                    cameras=tuple(json.loads(meta["cameras"])),
                )
        except Exception as error:
            raise ValueError(f"cannot read DINO projection {path}: {error}") from error
        if mean.ndim != 1 or components.ndim != 2 or components.shape[0] != mean.shape[0]:
            raise ValueError(f"DINO projection {path}: mean {mean.shape} and components {components.shape} disagree")
        return projection

    def check(self, dino: DinoFeatures, image_size, cameras, where: str) -> None:
        """Raise :class:`DinoMismatchError` unless ``dino``, ``image_size`` and ``cameras`` are what it was fitted
        with (``where`` names the projection in the message)."""
        if dino.fingerprint != self.weights_sha256:
            raise DinoMismatchError(
                f"the DINO projection {where} was fitted with weights {self.weights!r} (sha256 {self.weights_sha256}) "
                f"but the weights given, {dino.weights!r}, have sha256 {dino.fingerprint}: use the weights the "
                "dataset was recorded with"
            )
        if dino.dim != self.mean.shape[0]:
            raise DinoMismatchError(
                f"the DINO projection {where} takes {self.mean.shape[0]}-dim features, the weights give {dino.dim}"
            )
        found = {
            "image size": tuple(image_size),
            "DINO input size": dino.input_size_for(image_size),
            "cameras": tuple(cameras),
        }
        fitted = {
            "image size": self.image_size,
            "DINO input size": self.input_size,
            "cameras": self.cameras,
        }
        for name, value in found.items():
            if tuple(value) != tuple(fitted[name]):
                raise DinoMismatchError(
                    f"the DINO projection {where} was fitted with {name} {fitted[name]}, this setting has {value}"
                )


def resolve_projection(path: str | Path) -> Path:
    """A projection file, or ``PROJECTION_FILE`` inside a dataset root; ``FileNotFoundError`` naming the path."""
    path = Path(path).expanduser()
    if path.is_dir():
        path = path / PROJECTION_FILE
    if not path.is_file():
        raise FileNotFoundError(f"no DINO projection at {path} (record the dataset with --modalities ... dino)")
    return path


# ------------------------------------------------------------------------------------------------- real cameras
def backproject(view: CameraView) -> np.ndarray:
    """World xyz (H*W, 3) of every pixel of ``view.depth`` (row-major), through its intrinsics and pose."""
    height, width = view.depth.shape
    k = np.asarray(view.intrinsics, dtype=np.float64)
    v, u = np.mgrid[0:height, 0:width]
    z = np.asarray(view.depth, dtype=np.float64)
    local = np.stack([(u - k[0, 2]) / k[0, 0] * z, (v - k[1, 2]) / k[1, 1] * z, z], axis=-1).reshape(-1, 3)
    pose = np.asarray(view.pose, dtype=np.float64)
    return local @ pose[:3, :3].T + pose[:3, 3]


def rgbd_points(views: Sequence[CameraView], num_points: int, workspace_box, max_depth: float = 2.0) -> np.ndarray:
    """The fused (num_points, 3) float32 point cloud of RGB-D views (depth in (0, ``max_depth``) m, cropped to
    ``workspace_box``, farthest-point sampled as gym_bimanual's); what :meth:`DinoFeatures.point_features` lifts
    onto for real cameras."""
    from gym_bimanual.sensors.pointcloud import farthest_point_sample, in_box

    clouds = []
    for view in views:
        depth = np.asarray(view.depth).reshape(-1)
        xyz = backproject(view)
        clouds.append(xyz[(depth > 0) & (depth < max_depth) & in_box(xyz, workspace_box)])
    xyz = np.concatenate(clouds)
    if len(xyz) == 0:
        raise ValueError(f"no depth pixel lies inside the workspace box {workspace_box}")
    return xyz[farthest_point_sample(xyz, num_points)].astype(np.float32)


# ------------------------------------------------------------------------------------------------- the env side
DINO_NEEDS = ("rgb", "pointcloud", "depth")
"""gym_bimanual modalities the ``dino`` source reads (those not requested are dropped from the observation)."""


def env_modalities(modalities: Sequence[str]) -> tuple[str, ...]:
    """The gym_bimanual modalities to simulate for ``modalities`` (which may hold ``dino``)."""
    if "dino" in modalities and "semantic" in modalities:
        raise ValueError("modalities 'dino' and 'semantic' both produce observation.semantic: choose one")
    if "dino" not in modalities:
        return tuple(modalities)
    wanted = [m for m in modalities if m != "dino"]
    return tuple(dict.fromkeys(wanted + list(DINO_NEEDS)))


class DinoPointFeatures(gym.ObservationWrapper):
    """Adds ``semantic`` (N, 3 + C) = the point cloud's xyz + projected DINO features to a gym_bimanual env made
    with :func:`env_modalities`, and drops what only the features needed."""

    def __init__(
        self,
        env: gym.Env,
        modalities: Sequence[str],
        dino: DinoFeatures,
        channels: int,
        projection: Projection | None = None,
    ):
        super().__init__(env)
        base = env.unwrapped
        self.dino, self.channels, self.projection = dino, channels, projection
        self.image_size, self.cameras = tuple(base.image_size), tuple(base.cameras)
        self._drop = [m for m in DINO_NEEDS if m not in modalities]
        spaces = {k: v for k, v in env.observation_space.spaces.items() if k not in self._drop_keys()}
        n = env.observation_space["pointcloud"].shape[0]
        spaces["semantic"] = gym.spaces.Box(-np.inf, np.inf, (n, 3 + channels), dtype=np.float32)
        self.observation_space = gym.spaces.Dict(spaces)

    def _drop_keys(self) -> list[str]:
        return [{"rgb": "pixels"}.get(m, m) for m in self._drop]

    def views(self, obs: dict) -> list[CameraView]:
        geometry = self.env.unwrapped.camera_geometry()
        return [CameraView(obs["pixels"][c], obs["depth"][c], *geometry[c]) for c in self.cameras]

    def point_features(self, obs: dict) -> np.ndarray:
        """(N, D) DINO features of the observation's points (module doc)."""
        return self.dino.point_features(obs["pointcloud"][:, :3], self.views(obs))

    def fit_projection(self, seeds: Sequence[int]) -> Projection:
        """Fit and keep the projection on the points of the first frame of each seed's episode."""
        features = [self.point_features(self.env.reset(seed=int(s))[0]) for s in seeds]
        self.projection = Projection.fit(
            np.concatenate(features),
            self.channels,
            self.dino,
            self.image_size,
            self.cameras,
        )
        return self.projection

    def observation(self, obs: dict) -> dict:
        if self.projection is None:
            raise RuntimeError("DinoPointFeatures has no projection yet: load one or call fit_projection(seeds)")
        xyz = obs["pointcloud"][:, :3]
        channels = self.projection(self.point_features(obs))
        out = {k: v for k, v in obs.items() if k not in self._drop_keys()}
        out["semantic"] = np.concatenate([xyz, channels], axis=1).astype(np.float32)
        return out

    def cost(self) -> str:
        """One line: the network's time per camera frame and in all so far."""
        frames = max(self.dino.camera_frames, 1)
        return (
            f"dino: {1000 * self.dino.seconds / frames:.1f} ms per camera frame ({self.dino.camera_frames} camera "
            f"frames, {self.dino.seconds:.1f} s in the network, input {self.dino.input_size_for(self.image_size)})"
        )


def check_dataset_source(root: str | Path, modalities: Sequence[str]) -> None:
    """Raise ``ValueError`` if the dataset at ``root`` holds ``observation.semantic`` from the other source than
    ``modalities`` asks for (both are (N, 6), so appending would mix them silently)."""
    root = Path(root)
    info = root / "meta" / "info.json"
    if not info.is_file() or "observation.semantic" not in json.loads(info.read_text())["features"]:
        return
    has_projection = (root / PROJECTION_FILE).is_file()
    if "dino" in modalities and not has_projection:
        raise ValueError(
            f"{root} holds observation.semantic from the simulator's segmentation (no {PROJECTION_FILE}): record the "
            "dino features into another --root"
        )
    if "semantic" in modalities and has_projection:
        raise ValueError(
            f"{root} holds observation.semantic from DINO features ({PROJECTION_FILE}): record with --modalities "
            "... dino, or the segmentation stand-in into another --root"
        )


def wrap(
    env: gym.Env,
    modalities: Sequence[str],
    weights: str | None,
    projection: str | Path | None,
    channels: int = DEFAULT_CHANNELS,
    allow_download: bool = False,
) -> gym.Env:
    """``env`` with :class:`DinoPointFeatures` when ``modalities`` holds ``dino`` (else ``env`` itself).

    ``projection``: a projection file or dataset root; an existing one is loaded and checked against the weights
    (``weights=None``: those it names), a missing one leaves the wrapper to be fitted (recording a new dataset).
    """
    if "dino" not in modalities:
        return env
    loaded = None
    if projection is not None and (Path(projection).is_file() or (Path(projection) / PROJECTION_FILE).is_file()):
        loaded = Projection.load(projection)
        weights = weights or loaded.weights
    if weights is None:
        raise ValueError("the dino modality needs weights: --dino-weights / --env.dino_weights (a directory or hub id)")
    base = env.unwrapped
    dino = DinoFeatures.load(weights, allow_download, input_size=loaded.input_size if loaded else None)
    if loaded is not None:
        loaded.check(dino, base.image_size, base.cameras, str(resolve_projection(projection)))
        channels = loaded.channels
    return DinoPointFeatures(env, modalities, dino, channels, loaded)
