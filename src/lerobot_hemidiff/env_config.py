"""LeRobot env config ``bimanual``: runs the ``gym_bimanual`` tasks under ``lerobot-eval`` / ``lerobot-train``.

``lerobot-eval --env.type=bimanual --env.task=LiftTray-v0 --policy.path=...`` makes
``gym.make("gym_bimanual/LiftTray-v0", **gym_kwargs)``; LeRobot's ``preprocess_observation`` then renames the
observation to exactly the dataset keys of ``docs/interfaces.md``: ``pixels[<cam>]`` ->
``observation.images.<cam>``, ``agent_pos`` -> ``observation.state``, and ``pointcloud`` / ``tactile`` /
``semantic`` -> ``observation.<key>`` (passed through as float tensors). ``features`` / ``features_map`` declare
the same mapping (``dataset_writer.dataset_key``, the one the demonstrations were written with) for
``make_policy(env_cfg=...)``. With ``dino`` in ``modalities`` each env is wrapped in
``lerobot_hemidiff.perception.dino.DinoPointFeatures``: ``semantic`` then comes from DINOv2 features through the
training dataset's projection (``--env.dino_projection``) instead of the simulator's segmentation.

The features are the environment's: ``__post_init__`` reads the shapes from the sensor suite's observation space
(``gym_bimanual.sensors.observation_space``, no model built) and the defaults from ``gym_bimanual.constants``. Only
that constants module (plain Python) is imported with the plugin; the sensor suite when the config is built.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from gym_bimanual import constants
from gym_bimanual.constants import ACTION_DIM
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION

from lerobot_hemidiff.dataset_writer import dataset_key


def _all_modalities() -> list[str]:
    from gym_bimanual.sensors import MODALITIES

    return list(MODALITIES)


@EnvConfig.register_subclass("bimanual")
@dataclass
class BimanualEnvConfig(EnvConfig):
    """One ``gym_bimanual`` task (``--env.task`` without the ``gym_bimanual/`` prefix)."""

    task: str | None = "LiftTray-v0"
    """Task id: ``LiftTray-v0``, ``Handover-v0``, ``PegInHole-v0`` or ``OccludedRetrieve-v0``."""
    fps: int = round(constants.CONTROL_HZ)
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
    dino_projection: str | None = None
    """With ``dino`` in ``modalities``: the training dataset's root (or its ``meta/dino_projection.safetensors``),
    whose PCA projection turns DINO point features into ``observation.semantic``."""
    dino_weights: str | None = None
    """DINOv2 weights (a local directory or hub id); ``None``: the ones the projection was fitted with. Weights
    other than those raise ``DinoMismatchError``."""
    dino_allow_download: bool = False
    """Let a hub id download; by default weights are read from a directory or the local Hugging Face cache only."""
    environment_state: bool = False
    """Also observe ``observation.environment_state``, a copy of the robot state: what LeRobot's ``diffusion`` needs
    to run on the state alone (the blind baseline; the dataset needs it too: ``hemidiff-demos --environment-state``)."""
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(default_factory=dict)

    def __post_init__(self):
        from gym_bimanual.sensors import MODALITIES, SensorConfig, observation_space

        unknown = [m for m in self.modalities if m not in (*MODALITIES, "dino")]
        if unknown:
            raise ValueError(f"unknown modalities {unknown}; choose from {[*MODALITIES, 'dino']}")
        dino_channels = self._dino_channels()
        if self.fps <= 0:
            raise ValueError(f"fps must be positive, got {self.fps}")
        sensor_config = SensorConfig(
            cameras=tuple(self.cameras),
            image_size=tuple(self.image_size),
            modalities=tuple(m for m in self.modalities if m != "dino"),
            num_points=self.num_points,
            **({"workspace_box": self.workspace_box} if self.workspace_box is not None else {}),
        )
        self.features = {
            ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(ACTION_DIM,)),
            "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(ACTION_DIM,)),
        }
        if self.environment_state:
            self.features["environment_state"] = PolicyFeature(type=FeatureType.ENV, shape=(ACTION_DIM,))
        for name, space in observation_space(sensor_config).items():
            if name == "pixels":  # one image per camera
                for cam, image in space.spaces.items():
                    self.features[f"pixels/{cam}"] = PolicyFeature(type=FeatureType.VISUAL, shape=image.shape)
            else:
                self.features[name] = PolicyFeature(type=FeatureType.STATE, shape=space.shape)
        if dino_channels is not None:
            shape = (self.num_points, 3 + dino_channels)
            self.features["semantic"] = PolicyFeature(type=FeatureType.STATE, shape=shape)
        self.features_map = {key: ACTION if key == ACTION else dataset_key(key) for key in self.features}

    def _dino_channels(self) -> int | None:
        """C of the DINO projection when ``dino`` is observed (checks the projection is there), else None."""
        if "dino" not in self.modalities:
            return None
        from lerobot_hemidiff.perception import dino

        dino.env_modalities(self.modalities)  # dino and semantic together raise
        if self.dino_projection is None:
            raise ValueError(
                "--env.modalities has dino: set --env.dino_projection to the training dataset's root (it holds "
                f"{dino.PROJECTION_FILE})"
            )
        return dino.Projection.load(self.dino_projection).channels

    def create_envs(self, n_envs: int, use_async_envs: bool = False):
        """LeRobot's vector envs; with ``dino`` each env is wrapped in ``DinoPointFeatures`` (the dataset's
        projection, checked against the weights)."""
        if "dino" not in self.modalities:
            return super().create_envs(n_envs, use_async_envs)
        import gym_bimanual  # noqa: F401  (registers the tasks)
        import gymnasium as gym
        from gymnasium.vector import AutoresetMode

        from lerobot_hemidiff.perception import dino

        def make_one():
            env = gym.make(self.gym_id, disable_env_checker=self.disable_env_checker, **self.gym_kwargs)
            return dino.wrap(env, self.modalities, self.dino_weights, self.dino_projection,
                             allow_download=self.dino_allow_download)

        is_async = use_async_envs and n_envs > 1
        env_cls = gym.vector.AsyncVectorEnv if is_async else gym.vector.SyncVectorEnv
        extra = {"context": "forkserver"} if is_async else {}
        vec = env_cls([make_one] * n_envs, autoreset_mode=AutoresetMode.SAME_STEP, **extra)
        return {self.type: {0: vec}}

    @property
    def gym_kwargs(self) -> dict:
        from lerobot_hemidiff.perception.dino import env_modalities

        kwargs = {
            "cameras": tuple(self.cameras),
            "image_size": tuple(self.image_size),
            "modalities": env_modalities(self.modalities),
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
