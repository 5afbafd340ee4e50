"""LeRobot env config ``bimanual``: runs the ``gym_bimanual`` tasks under ``lerobot-eval`` / ``lerobot-train``.

``lerobot-eval --env.type=bimanual --env.task=LiftTray-v0 --policy.path=...`` makes
``gym.make("gym_bimanual/LiftTray-v0", **gym_kwargs)``; LeRobot's ``preprocess_observation`` then renames the
observation to exactly the dataset keys of ``docs/interfaces.md``: ``pixels[<cam>]`` ->
``observation.images.<cam>``, ``agent_pos`` -> ``observation.state``, and ``pointcloud`` / ``tactile`` /
``semantic`` -> ``observation.<key>`` (passed through as float tensors). ``features`` / ``features_map`` declare
the same mapping for ``make_policy(env_cfg=...)``.

The features are the environment's: ``__post_init__`` reads the shapes from the sensor suite's observation space
(``gym_bimanual.sensors.observation_space``, no model built) and the defaults from ``gym_bimanual.constants``. Only
that constants module (plain Python) is imported with the plugin; the sensor suite when the config is built.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_IMAGES, OBS_STATE, OBS_STR

from gym_bimanual import constants
from gym_bimanual.constants import ACTION_DIM


def _all_modalities() -> list[str]:
    from gym_bimanual.sensors import MODALITIES

    return list(MODALITIES)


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
    cameras: list[str] = field(default_factory=lambda: list(constants.CAMERAS))
    """Cameras rendered (images and point-cloud views)."""
    image_size: tuple[int, int] = constants.IMAGE_SIZE
    """Image (height, width) in pixels."""
    modalities: list[str] = field(default_factory=_all_modalities)
    """Observed modalities (the robot state is always observed); default: every modality of the sensor suite."""
    num_points: int = constants.NUM_POINTS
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
    render_size: list[int] = field(default_factory=lambda: list(constants.RENDER_SIZE))
    """(height, width) of ``env.render()``, the evaluation videos' frames: a render camera of its own, so the
    observed images keep ``image_size``."""
    environment_state: bool = False
    """Also observe ``observation.environment_state``, a copy of the robot state: what LeRobot's ``diffusion`` needs
    to run on the state alone (the blind baseline; the dataset needs it too: ``hemidiff-demos --environment-state``)."""
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(default_factory=dict)

    def __post_init__(self):
        from gym_bimanual.sensors import MODALITIES, SensorConfig, observation_space

        unknown = [m for m in self.modalities if m not in MODALITIES]
        if unknown:
            raise ValueError(f"unknown modalities {unknown}; choose from {list(MODALITIES)}")
        if self.fps <= 0:
            raise ValueError(f"fps must be positive, got {self.fps}")
        sensor_config = SensorConfig(
            cameras=tuple(self.cameras),
            image_size=tuple(self.image_size),
            modalities=tuple(self.modalities),
            num_points=self.num_points,
            **({"workspace_box": self.workspace_box} if self.workspace_box is not None else {}),
        )
        self.features = {
            ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(ACTION_DIM,)),
            "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(ACTION_DIM,)),
        }
        self.features_map = {ACTION: ACTION, "agent_pos": OBS_STATE}
        if self.environment_state:
            self.features["environment_state"] = PolicyFeature(type=FeatureType.ENV, shape=(ACTION_DIM,))
            self.features_map["environment_state"] = OBS_ENV_STATE
        for name, space in observation_space(sensor_config).items():
            if name == "pixels":  # one image per camera
                for cam, image in space.spaces.items():
                    self.features[f"pixels/{cam}"] = PolicyFeature(type=FeatureType.VISUAL, shape=image.shape)
                    self.features_map[f"pixels/{cam}"] = f"{OBS_IMAGES}.{cam}"
            else:
                self.features[name] = PolicyFeature(type=FeatureType.STATE, shape=space.shape)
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
            "render_size": tuple(self.render_size),
            "environment_state": self.environment_state,
        }
        if self.workspace_box is not None:
            kwargs["workspace_box"] = tuple(tuple(corner) for corner in self.workspace_box)
        if self.episode_length is not None:
            kwargs["max_episode_steps"] = self.episode_length
        return kwargs
