"""Test-time perturbations for robustness studies, reproducible by seed.

``perturbations`` is a dict naming any of the perturbations below, each with a dict of its fields (``{}`` or
``True`` for the defaults; ``drop_modality`` also takes just the modality name)::

    {"occlusion_patch": {"camera": "top", "size": 0.3},        # a painted square on one camera's image
     "tactile_failure": {"arm": "left", "mode": "noise"},      # one arm's two pad channels zero or noise
     "viewpoint_shift": {"camera": "top", "translation": 0.03, "rotation_deg": 3.0},
     "lighting": {"brightness": (0.3, 0.6)},                   # every light scaled by one random factor
     "push": {"body": "tray", "step": 20, "speed": 0.3},       # a horizontal velocity kick to an object
     "drop_modality": {"name": "pointcloud", "fill": "nan"}}   # a whole modality zeros (or NaN)

Hooks the environment calls: ``on_reset(model, data)`` after objects are placed and before ``mj_forward`` (draws
this episode's parameters from the generator and edits the model: camera pose, lights), ``on_step(model, data,
step)`` before each physics step of control step ``step`` (the push, applied once), and ``on_observation(obs)``
on every observation (painting, tactile failure, dropped modality). ``excluded_pixels(image_size)`` gives the
occluded pixels per camera, for ``SensorSuite.observe(..., excluded_pixels=...)`` to leave out of the point
cloud. Model edits are undone at the next ``on_reset``: the nominal camera and light values are remembered per
model (weakly), so a fresh ``Perturbations`` per episode does not accumulate shifts.
"""

from __future__ import annotations

import dataclasses
import weakref
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

ARM_TACTILE_CHANNELS = {"left": (0, 1), "right": (2, 3)}
"""Tactile image channels of each arm's two finger pads (``docs/interfaces.md`` channel order)."""
MODALITY_KEYS = {
    "rgb": "pixels",
    "pointcloud": "pointcloud",
    "tactile": "tactile",
    "semantic": "semantic",
    "state": "agent_pos",
}
"""Observation key of each modality ``drop_modality`` can drop."""


@dataclass(frozen=True)
class OcclusionPatch:
    """A square of solid colour painted on one camera's image (those pixels also leave the point cloud)."""

    camera: str = "top"
    """Camera whose image is occluded."""
    size: float = 0.3
    """Patch side as a fraction of the image height (rows) and width (columns)."""
    color: tuple[int, int, int] = (0, 0, 0)
    """Paint colour, uint8 RGB."""
    center: tuple[float, float] | None = None
    """Patch centre (row, column) as image fractions; ``None``: drawn at random each episode."""

    def __post_init__(self):
        if not 0 < self.size <= 1:
            raise ValueError(f"occlusion_patch.size must be in (0, 1], got {self.size}")


@dataclass(frozen=True)
class TactileFailure:
    """One arm's two tactile pads fail."""

    arm: str = "left"
    """Which arm's pads fail: ``left`` or ``right``."""
    mode: str = "zeros"
    """``zeros`` (dead pads) or ``noise`` (readings replaced by ``|N(0, noise_mm)|``)."""
    noise_mm: float = 0.5
    """Noise scale in millimetres for ``mode="noise"``."""

    def __post_init__(self):
        if self.arm not in ARM_TACTILE_CHANNELS:
            raise ValueError(f"tactile_failure.arm must be 'left' or 'right', got {self.arm!r}")
        if self.mode not in ("zeros", "noise"):
            raise ValueError(f"tactile_failure.mode must be 'zeros' or 'noise', got {self.mode!r}")


@dataclass(frozen=True)
class ViewpointShift:
    """One camera moved and turned a little (a bumped camera mount)."""

    camera: str = "top"
    """Camera that moves."""
    translation: float = 0.03
    """Shift distance in metres, in a random direction."""
    rotation_deg: float = 3.0
    """Rotation in degrees about a random axis."""


@dataclass(frozen=True)
class Lighting:
    """All lights (and the headlight) dimmed or brightened by one random factor per episode."""

    brightness: tuple[float, float] = (0.3, 0.6)
    """Range the diffuse/ambient scale factor is drawn from (1 = unchanged)."""

    def __post_init__(self):
        low, high = self.brightness
        if not 0 <= low <= high:
            raise ValueError(f"lighting.brightness must be (low, high) with 0 <= low <= high, got {self.brightness}")


@dataclass(frozen=True)
class Push:
    """A sudden horizontal velocity change of an object (an external push) at one control step."""

    body: str | None = None
    """Body pushed (it must have a free joint); ``None``: the environment's default push body."""
    step: int = 20
    """Control step at which the push happens."""
    speed: float = 0.3
    """Velocity change in m/s."""
    direction: tuple[float, float, float] | None = None
    """World-frame push direction; ``None``: a random horizontal direction each episode."""


@dataclass(frozen=True)
class DropModality:
    """A whole modality lost: its observation is all zeros or all NaN."""

    name: str = "rgb"
    """Modality: ``rgb`` (every camera), ``pointcloud``, ``tactile``, ``semantic`` or ``state``."""
    fill: str = "zeros"
    """``zeros`` or ``nan`` (not for ``rgb``: uint8 images cannot hold NaN)."""

    def __post_init__(self):
        if self.name not in MODALITY_KEYS:
            raise ValueError(f"drop_modality.name must be one of {list(MODALITY_KEYS)}, got {self.name!r}")
        if self.fill not in ("zeros", "nan"):
            raise ValueError(f"drop_modality.fill must be 'zeros' or 'nan', got {self.fill!r}")
        if self.fill == "nan" and self.name == "rgb":
            raise ValueError("drop_modality: rgb images are uint8 and cannot be NaN; use fill='zeros'")


KINDS = {
    "occlusion_patch": OcclusionPatch,
    "tactile_failure": TactileFailure,
    "viewpoint_shift": ViewpointShift,
    "lighting": Lighting,
    "push": Push,
    "drop_modality": DropModality,
}
"""Perturbation name -> its settings dataclass."""

_NOMINAL: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
"""Per model: the unperturbed camera poses and light values, captured the first time a model is perturbed."""


def parse_perturbations(config: dict | None) -> dict[str, Any]:
    """Validate a perturbation dict into ``{name: settings dataclass}``; ``ValueError`` naming any problem."""
    if config is None:
        return {}
    if not isinstance(config, dict):
        raise TypeError(f"perturbations must be a dict, got {type(config).__name__}")
    unknown = sorted(set(config) - set(KINDS))
    if unknown:
        raise ValueError(f"unknown perturbations {unknown}; known: {sorted(KINDS)}")
    parsed = {}
    for name, value in config.items():
        if value is True or value is None:
            value = {}
        elif name == "drop_modality" and isinstance(value, str):
            value = {"name": value}
        if not isinstance(value, dict):
            raise TypeError(f"perturbation {name!r} takes a dict of settings, got {value!r}")
        fields = {f.name for f in dataclasses.fields(KINDS[name])}
        bad = sorted(set(value) - fields)
        if bad:
            raise ValueError(f"perturbation {name!r} has unknown settings {bad}; it takes {sorted(fields)}")
        parsed[name] = KINDS[name](**{k: tuple(v) if isinstance(v, list) else v for k, v in value.items()})
    return parsed


def _nominal(model: mujoco.MjModel) -> dict[str, np.ndarray]:
    if model not in _NOMINAL:
        _NOMINAL[model] = {
            "cam_pos": model.cam_pos.copy(),
            "cam_quat": model.cam_quat.copy(),
            "light_diffuse": model.light_diffuse.copy(),
            "light_ambient": model.light_ambient.copy(),
            "headlight_diffuse": np.array(model.vis.headlight.diffuse),
            "headlight_ambient": np.array(model.vis.headlight.ambient),
        }
    return _NOMINAL[model]


def _restore(model: mujoco.MjModel) -> None:
    nominal = _nominal(model)
    model.cam_pos[:] = nominal["cam_pos"]
    model.cam_quat[:] = nominal["cam_quat"]
    model.light_diffuse[:] = nominal["light_diffuse"]
    model.light_ambient[:] = nominal["light_ambient"]
    model.vis.headlight.diffuse = nominal["headlight_diffuse"]
    model.vis.headlight.ambient = nominal["headlight_ambient"]


def _unit(rng: np.random.Generator, dims: int = 3) -> np.ndarray:
    v = rng.normal(size=dims)
    return v / np.linalg.norm(v)


def _camera(model: mujoco.MjModel, name: str) -> int:
    cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name)
    if cam < 0:
        raise ValueError(
            f"perturbation names unknown camera {name!r}; cameras: {[model.camera(i).name for i in range(model.ncam)]}"
        )
    return cam


class Perturbations:
    """The perturbations of one environment: parse once, then call the hooks (see the module doc)."""

    def __init__(
        self,
        config: dict | None,
        rng: np.random.Generator | int | None,
        default_push_body: str | None = None,
    ):
        self.settings = parse_perturbations(config)
        self.rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        self.default_push_body = default_push_body
        push = self.settings.get("push")
        if push is not None and push.body is None and default_push_body is None:
            raise ValueError("push needs a body: set perturbations['push']['body'] or the environment's default")
        self._patch_center: tuple[float, float] | None = None
        self._push_dof: int | None = None
        self._push_velocity: np.ndarray | None = None
        self._pushed = False
        self.brightness: float | None = None
        """This episode's lighting factor (after ``on_reset``)."""

    # ----------------------------------------------------------------------------------------------- hooks
    def on_reset(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        rng: np.random.Generator | None = None,
    ) -> None:
        """Undo last episode's model edits, then draw and apply this episode's (``rng`` replaces the generator)."""
        if rng is not None:
            self.rng = rng
        _restore(model)
        s = self.settings
        if "occlusion_patch" in s:
            patch = s["occlusion_patch"]
            _camera(model, patch.camera)
            half = patch.size / 2
            self._patch_center = patch.center or tuple(self.rng.uniform(half, 1 - half, 2))
        if "viewpoint_shift" in s:
            shift = s["viewpoint_shift"]
            cam = _camera(model, shift.camera)
            model.cam_pos[cam] += shift.translation * _unit(self.rng)
            turn = np.empty(4)
            mujoco.mju_axisAngle2Quat(turn, _unit(self.rng), np.deg2rad(shift.rotation_deg))
            quat = np.empty(4)
            mujoco.mju_mulQuat(quat, model.cam_quat[cam].copy(), turn)
            model.cam_quat[cam] = quat
        if "lighting" in s:
            self.brightness = float(self.rng.uniform(*s["lighting"].brightness))
            model.light_diffuse[:] *= self.brightness
            model.light_ambient[:] *= self.brightness
            model.vis.headlight.diffuse = np.array(model.vis.headlight.diffuse) * self.brightness
            model.vis.headlight.ambient = np.array(model.vis.headlight.ambient) * self.brightness
        if "push" in s:
            push = s["push"]
            name = push.body or self.default_push_body
            body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
            if body < 0:
                raise ValueError(f"push body {name!r} is not in the model")
            free = [j for j in range(model.body_jntadr[body], model.body_jntadr[body] + model.body_jntnum[body])
                    if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]  # fmt: skip
            if not free:
                raise ValueError(f"push body {name!r} has no free joint: only free objects can be pushed")
            self._push_dof = int(model.jnt_dofadr[free[0]])
            direction = (
                np.asarray(push.direction, float) if push.direction is not None else np.append(_unit(self.rng, 2), 0.0)
            )
            self._push_velocity = push.speed * direction / np.linalg.norm(direction)
            self._pushed = False

    def on_step(self, model: mujoco.MjModel, data: mujoco.MjData, step: int) -> None:
        """Before a physics step of control step ``step``: the push, once, at its step."""
        push = self.settings.get("push")
        if push is not None and not self._pushed and step >= push.step:
            data.qvel[self._push_dof : self._push_dof + 3] += self._push_velocity
            self._pushed = True

    def on_observation(self, obs: dict) -> dict:
        """A perturbed copy of ``obs`` (arrays that change are copied; the rest are shared)."""
        obs = dict(obs)
        s = self.settings
        if "occlusion_patch" in s:
            patch = s["occlusion_patch"]
            image = self._observed(obs, "pixels", "occlusion_patch").get(patch.camera)
            if image is None:
                raise ValueError(f"occlusion_patch camera {patch.camera!r} is not among the observed cameras")
            image = image.copy()
            image[self._patch_mask(image.shape[:2])] = patch.color
            obs["pixels"] = {**obs["pixels"], patch.camera: image}
        if "tactile_failure" in s:
            failure = s["tactile_failure"]
            tactile = self._observed(obs, "tactile", "tactile_failure").copy()
            channels = list(ARM_TACTILE_CHANNELS[failure.arm])
            if failure.mode == "zeros":
                tactile[..., channels] = 0.0
            else:
                shape = tactile[..., channels].shape
                tactile[..., channels] = np.abs(self.rng.normal(0.0, failure.noise_mm, shape)).astype(tactile.dtype)
            obs["tactile"] = tactile
        if "drop_modality" in s:
            drop = s["drop_modality"]
            key = MODALITY_KEYS[drop.name]
            value = self._observed(obs, key, "drop_modality")
            if key == "pixels":
                obs[key] = {cam: np.zeros_like(img) for cam, img in value.items()}
            else:
                obs[key] = np.full_like(value, np.nan if drop.fill == "nan" else 0.0)
        return obs

    def excluded_pixels(self, image_size: tuple[int, int]) -> dict[str, np.ndarray]:
        """Per camera, a bool (H, W) mask of the pixels this episode's occlusion patch hides (empty: none)."""
        if "occlusion_patch" not in self.settings:
            return {}
        return {self.settings["occlusion_patch"].camera: self._patch_mask(image_size)}

    # ----------------------------------------------------------------------------------------------- helpers
    def _patch_mask(self, image_size: tuple[int, int]) -> np.ndarray:
        if self._patch_center is None:
            raise RuntimeError("on_reset must run before the occlusion patch is applied")
        height, width = image_size
        size = self.settings["occlusion_patch"].size
        mask = np.zeros((height, width), dtype=bool)
        rows, cols = max(1, round(size * height)), max(1, round(size * width))
        top = int(np.clip(round(self._patch_center[0] * height - rows / 2), 0, height - rows))
        left = int(np.clip(round(self._patch_center[1] * width - cols / 2), 0, width - cols))
        mask[top : top + rows, left : left + cols] = True
        return mask

    @staticmethod
    def _observed(obs: dict, key: str, perturbation: str):
        if key not in obs:
            raise ValueError(f"{perturbation} needs observation {key!r}, which this environment does not produce")
        return obs[key]
