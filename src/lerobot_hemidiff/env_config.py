"""LeRobot env config ``bimanual``: runs the ``gym_bimanual`` tasks under ``lerobot-eval`` / ``lerobot-train``.

``lerobot-eval --env.type=bimanual --env.task=LiftTray-v0 --policy.path=...`` makes
``gym.make("gym_bimanual/LiftTray-v0", **gym_kwargs)``; LeRobot's ``preprocess_observation`` then renames the
observation to exactly the dataset keys of ``docs/interfaces.md``: ``pixels[<cam>]`` ->
``observation.images.<cam>``, ``agent_pos`` -> ``observation.state``, and ``pointcloud`` / ``tactile`` /
``semantic`` -> ``observation.<key>`` (passed through as float tensors). ``features`` / ``features_map`` declare
the same mapping for ``make_policy(env_cfg=...)``.

The environment package is imported only when the config is built (``__post_init__`` reads the sensor sizes) or
the environment is made, never when the policy plugin is imported.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_IMAGES, OBS_STATE, OBS_STR

ACTION_DIM = 14
"""ALOHA layout: 6 joints + gripper per arm."""
EXTRA_OBSERVATIONS = ("pointcloud", "tactile", "semantic")
"""Non-image modalities, each observed under its own name and fed to the policy as ``observation.<name>``."""


@EnvConfig.register_subclass("bimanual")
@dataclass
class BimanualEnvConfig(EnvConfig):
    """One ``gym_bimanual`` task (``--env.task`` without the ``gym_bimanual/`` prefix)."""

    task: str | None = "LiftTray-v0"
    """Task id: ``LiftTray-v0``, ``Handover-v0``, ``PegInHole-v0`` or ``OccludedRetrieve-v0``."""
    fps: int = 10
    """Control rate (Hz); also the environment's ``control_hz``."""
    episode_length: int | None = None
    """Step limit per episode; ``None``: the task's registered ``max_episode_steps``."""
    cameras: list[str] = field(default_factory=lambda: ["top", "left_wrist", "right_wrist"])
    """Cameras rendered (images and point-cloud views)."""
    image_size: tuple[int, int] = (96, 128)
    """Image (height, width) in pixels."""
    modalities: list[str] = field(default_factory=lambda: ["rgb", "pointcloud", "tactile", "semantic"])
    """Observed modalities (the robot state is always observed)."""
    num_points: int = 512
    """Points per point cloud / semantic cloud."""
    workspace_box: list[list[float]] | None = None
    """World-frame point-cloud crop box ``[[x0, y0, z0], [x1, y1, z1]]`` (m), as the demonstrations were recorded
    (``hemidiff-demos --workspace-box``); ``None``: the environment's default, which keeps the table top."""
    difficulty: dict[str, Any] | str = "easy"
    """``easy`` / ``medium`` / ``hard`` or a dict of the task's difficulty fields (JSON on the command line)."""
    perturbations: dict[str, Any] | None = None
    """Test-time perturbations (``gym_bimanual.perturbations``), e.g. ``{"tactile_failure": {"arm": "left"}}``."""
    render_mode: str = "rgb_array"
    """Gymnasium render mode (videos of evaluation episodes)."""
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(default_factory=dict)

    def __post_init__(self):
        from gym_bimanual.sensors import MODALITIES
        from gym_bimanual.sensors.semantic import SEMANTIC_CHANNELS
        from gym_bimanual.sensors.tactile import RESOLUTION

        unknown = [m for m in self.modalities if m not in MODALITIES]
        if unknown:
            raise ValueError(f"unknown modalities {unknown}; choose from {list(MODALITIES)}")
        if self.fps <= 0:
            raise ValueError(f"fps must be positive, got {self.fps}")
        height, width = self.image_size
        shapes = {
            "pointcloud": (self.num_points, 6),
            "tactile": (RESOLUTION, RESOLUTION, 4),
            "semantic": (self.num_points, 3 + SEMANTIC_CHANNELS),
        }
        self.features = {
            ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(ACTION_DIM,)),
            "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(ACTION_DIM,)),
        }
        self.features_map = {ACTION: ACTION, "agent_pos": OBS_STATE}
        if "rgb" in self.modalities:
            for cam in self.cameras:
                self.features[f"pixels/{cam}"] = PolicyFeature(type=FeatureType.VISUAL, shape=(height, width, 3))
                self.features_map[f"pixels/{cam}"] = f"{OBS_IMAGES}.{cam}"
        for name in EXTRA_OBSERVATIONS:
            if name in self.modalities:
                self.features[name] = PolicyFeature(type=FeatureType.STATE, shape=shapes[name])
                self.features_map[name] = f"{OBS_STR}.{name}"

    @property
    def gym_kwargs(self) -> dict:
        kwargs = {
            "cameras": tuple(self.cameras),
            "image_size": tuple(self.image_size),
            "modalities": tuple(self.modalities),
            "num_points": self.num_points,
            "control_hz": self.fps,
            "difficulty": self.difficulty,
            "perturbations": self.perturbations,
            "render_mode": self.render_mode,
        }
        if self.workspace_box is not None:
            kwargs["workspace_box"] = tuple(tuple(corner) for corner in self.workspace_box)
        if self.episode_length is not None:
            kwargs["max_episode_steps"] = self.episode_length
        return kwargs
