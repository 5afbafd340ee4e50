"""Test-time perturbations for robustness studies, reproducible by seed.

``perturbations`` is a dict naming any of the perturbations below, each with a dict of its fields (``{}`` or
``True`` for the defaults; ``drop_modality`` also takes just the modality name)::

    {"occlusion_patch": {"camera": "top", "size": 0.3},        # a painted square on one camera's image
     "tactile_failure": {"arm": "left", "mode": "noise"},      # one arm's two pad channels zero or noise
     "viewpoint_shift": {"camera": "top", "translation": 0.03, "rotation_deg": 3.0},
     "lighting": {"brightness": (0.3, 0.6)},                   # every light scaled by one random factor
     "push": {"body": "tray", "step": 20, "speed": 0.3},       # a horizontal velocity kick to an object
     "drop_modality": {"name": "pointcloud", "fill": "nan"}}   # a whole modality zeros (or NaN)

Each perturbation is a frozen settings dataclass that also carries its behaviour (:class:`Perturbation`'s
hooks); what it draws per episode goes in an ``episode`` dict that :class:`Perturbations` keeps for it.
Hooks the environment calls on :class:`Perturbations`, which calls each perturbation's in the order of ``KINDS``:
``on_reset(model, data)`` after objects are placed and before ``mj_forward`` (draws this episode's parameters from
the generator and edits the model: camera pose, lights), ``on_step(model, data, step)`` before each physics step of
control step ``step`` (the push, applied once), and ``on_observation(obs)`` on every observation (painting, tactile
failure, dropped modality). ``excluded_pixels(image_size)`` gives the occluded pixels per camera, for
``SensorSuite.observe(..., excluded_pixels=...)`` to leave out of the point cloud. Model edits are undone at the
next ``on_reset``: the nominal camera and light values are remembered per model (weakly), so a fresh
``Perturbations`` per episode does not accumulate shifts.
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


class Perturbation:
    """The hooks of one perturbation; each does nothing unless the perturbation overrides it. ``episode`` is this
    perturbation's own dict of what it drew for the current episode (filled by ``on_reset``)."""

    def on_reset(self, model: mujoco.MjModel, episode: dict, rng: np.random.Generator) -> None:
        """Draw this episode's parameters into ``episode`` and edit the (restored) model."""

    def on_step(self, data: mujoco.MjData, episode: dict, step: int) -> None:
        """Before each physics step of control step ``step``."""

    def on_observation(self, obs: dict, episode: dict, rng: np.random.Generator) -> dict:
        """A perturbed copy of ``obs`` (a shallow copy: replace, never edit, the arrays)."""
        return obs

    def excluded_pixels(self, episode: dict, image_size: tuple[int, int]) -> dict[str, np.ndarray]:
        """Per camera, a bool (H, W) mask of pixels to leave out of the point cloud."""
        return {}


def _observed(obs: dict, key: str, perturbation: str):
    if key not in obs:
        raise ValueError(f"{perturbation} needs observation {key!r}, which this environment does not produce")
    return obs[key]


def _unit(rng: np.random.Generator, dims: int = 3) -> np.ndarray:
    v = rng.normal(size=dims)
    return v / np.linalg.norm(v)


def _camera(model: mujoco.MjModel, name: str) -> int:
    from gym_bimanual.sensors.cameras import (
        camera_id,  # lazily: the sensors package is optional
    )

    try:
        return camera_id(model, name)
    except ValueError as error:
        raise ValueError(f"perturbation names {error}") from None


@dataclass(frozen=True)
class OcclusionPatch(Perturbation):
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

    def on_reset(self, model, episode, rng):
        _camera(model, self.camera)
        half = self.size / 2
        episode["center"] = self.center or tuple(rng.uniform(half, 1 - half, 2))

    def on_observation(self, obs, episode, rng):
        image = _observed(obs, "pixels", "occlusion_patch").get(self.camera)
        if image is None:
            raise ValueError(f"occlusion_patch camera {self.camera!r} is not among the observed cameras")
        image = image.copy()
        image[self.mask(episode, image.shape[:2])] = self.color
        return {**obs, "pixels": {**obs["pixels"], self.camera: image}}

    def excluded_pixels(self, episode, image_size):
        return {self.camera: self.mask(episode, image_size)}

    def mask(self, episode: dict, image_size: tuple[int, int]) -> np.ndarray:
        """Bool (H, W): the patch at this episode's centre."""
        if "center" not in episode:
            raise RuntimeError("on_reset must run before the occlusion patch is applied")
        height, width = image_size
        mask = np.zeros((height, width), dtype=bool)
        rows, cols = max(1, round(self.size * height)), max(1, round(self.size * width))
        top = int(np.clip(round(episode["center"][0] * height - rows / 2), 0, height - rows))
        left = int(np.clip(round(episode["center"][1] * width - cols / 2), 0, width - cols))
        mask[top : top + rows, left : left + cols] = True
        return mask


@dataclass(frozen=True)
class TactileFailure(Perturbation):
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

    def on_observation(self, obs, episode, rng):
        tactile = _observed(obs, "tactile", "tactile_failure").copy()
        channels = list(ARM_TACTILE_CHANNELS[self.arm])
        if self.mode == "zeros":
            tactile[..., channels] = 0.0
        else:
            shape = tactile[..., channels].shape
            tactile[..., channels] = np.abs(rng.normal(0.0, self.noise_mm, shape)).astype(tactile.dtype)
        return {**obs, "tactile": tactile}


@dataclass(frozen=True)
class ViewpointShift(Perturbation):
    """One camera moved and turned a little (a bumped camera mount)."""

    camera: str = "top"
    """Camera that moves."""
    translation: float = 0.03
    """Shift distance in metres, in a random direction."""
    rotation_deg: float = 3.0
    """Rotation in degrees about a random axis."""

    def on_reset(self, model, episode, rng):
        cam = _camera(model, self.camera)
        model.cam_pos[cam] += self.translation * _unit(rng)
        turn = np.empty(4)
        mujoco.mju_axisAngle2Quat(turn, _unit(rng), np.deg2rad(self.rotation_deg))
        quat = np.empty(4)
        mujoco.mju_mulQuat(quat, model.cam_quat[cam].copy(), turn)
        model.cam_quat[cam] = quat


@dataclass(frozen=True)
class Lighting(Perturbation):
    """All lights (and the headlight) dimmed or brightened by one random factor per episode."""

    brightness: tuple[float, float] = (0.3, 0.6)
    """Range the diffuse/ambient scale factor is drawn from (1 = unchanged)."""

    def __post_init__(self):
        low, high = self.brightness
        if not 0 <= low <= high:
            raise ValueError(f"lighting.brightness must be (low, high) with 0 <= low <= high, got {self.brightness}")

    def on_reset(self, model, episode, rng):
        factor = episode["brightness"] = float(rng.uniform(*self.brightness))
        model.light_diffuse[:] *= factor
        model.light_ambient[:] *= factor
        model.vis.headlight.diffuse = np.array(model.vis.headlight.diffuse) * factor
        model.vis.headlight.ambient = np.array(model.vis.headlight.ambient) * factor


@dataclass(frozen=True)
class Push(Perturbation):
    """A sudden horizontal velocity change of an object (an external push) at one control step."""

    body: str | None = None
    """Body pushed (it must have a free joint); ``None``: the environment's default push body."""
    step: int = 20
    """Control step at which the push happens."""
    speed: float = 0.3
    """Velocity change in m/s."""
    direction: tuple[float, float, float] | None = None
    """World-frame push direction; ``None``: a random horizontal direction each episode."""

    def on_reset(self, model, episode, rng):
        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, self.body)
        if body < 0:
            raise ValueError(f"push body {self.body!r} is not in the model")
        free = [j for j in range(model.body_jntadr[body], model.body_jntadr[body] + model.body_jntnum[body])
                if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]  # fmt: skip
        if not free:
            raise ValueError(f"push body {self.body!r} has no free joint: only free objects can be pushed")
        direction = np.asarray(self.direction, float) if self.direction is not None else np.append(_unit(rng, 2), 0.0)
        episode.update(dof=int(model.jnt_dofadr[free[0]]), velocity=self.speed * direction / np.linalg.norm(direction))
        episode["pushed"] = False

    def on_step(self, data, episode, step):
        if not episode["pushed"] and step >= self.step:
            data.qvel[episode["dof"] : episode["dof"] + 3] += episode["velocity"]
            episode["pushed"] = True


@dataclass(frozen=True)
class DropModality(Perturbation):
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

    def on_observation(self, obs, episode, rng):
        key = MODALITY_KEYS[self.name]
        value = _observed(obs, key, "drop_modality")
        if key == "pixels":
            return {**obs, key: {cam: np.zeros_like(img) for cam, img in value.items()}}
        return {**obs, key: np.full_like(value, np.nan if self.fill == "nan" else 0.0)}


KINDS = {
    "occlusion_patch": OcclusionPatch,
    "tactile_failure": TactileFailure,
    "viewpoint_shift": ViewpointShift,
    "lighting": Lighting,
    "push": Push,
    "drop_modality": DropModality,
}
"""Perturbation name -> its settings dataclass, in the order their hooks run."""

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
    return {name: parsed[name] for name in KINDS if name in parsed}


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
        push = self.settings.get("push")
        if push is not None and push.body is None:
            if default_push_body is None:
                raise ValueError("push needs a body: set perturbations['push']['body'] or the environment's default")
            self.settings["push"] = dataclasses.replace(push, body=default_push_body)
        self._episode: dict[str, dict] = {name: {} for name in self.settings}

    @property
    def brightness(self) -> float | None:
        """This episode's lighting factor (after ``on_reset``; None without ``lighting``)."""
        return self._episode.get("lighting", {}).get("brightness")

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
        for name, perturbation in self.settings.items():
            self._episode[name] = {}
            perturbation.on_reset(model, self._episode[name], self.rng)

    def on_step(self, model: mujoco.MjModel, data: mujoco.MjData, step: int) -> None:
        """Before a physics step of control step ``step`` (the push, once, at its step)."""
        for name, perturbation in self.settings.items():
            perturbation.on_step(data, self._episode[name], step)

    def on_observation(self, obs: dict) -> dict:
        """A perturbed copy of ``obs`` (arrays that change are copied; the rest are shared)."""
        obs = dict(obs)
        for name, perturbation in self.settings.items():
            obs = perturbation.on_observation(obs, self._episode[name], self.rng)
        return obs

    def excluded_pixels(self, image_size: tuple[int, int]) -> dict[str, np.ndarray]:
        """Per camera, a bool (H, W) mask of the pixels this episode's occlusion patch hides (empty: none)."""
        masks: dict[str, np.ndarray] = {}
        for name, perturbation in self.settings.items():
            masks.update(perturbation.excluded_pixels(self._episode[name], image_size))
        return masks
