"""LeRobot's two ALOHA simulation tasks (gym-aloha), defined once, and their environment as ``lerobot-eval`` builds it.

A task is named by its gym id without the ``gym_aloha/`` prefix, the value ``--env.task`` of ``--env.type=aloha``
takes (``AlohaTransferCube-v0``, ``AlohaInsertion-v0``). Episode length and rate are LeRobot's ``AlohaEnv`` defaults
(400 steps at 50 fps; gym-aloha's own ``DT`` is 0.02 s).

``make_env(name)`` is the single env ``lerobot-eval`` vectorises for ``--env.type=aloha --env.task=name``: same gym id,
same ``gym_kwargs`` (observation ``{"pixels": {"top": uint8 (480, 640, 3)}, "agent_pos": float64 (14,)}``), same
time limit. Its task renders three 480x640 cameras on every ``reset``/``step``; inside ``without_rendering(env)`` it
renders none: physics, ``before_step`` and reward are the env's own (only the task's ``get_observation`` is replaced),
and ``obs["pixels"]["top"]`` is an empty ``(0, 0, 3)`` array. ``render_top(env, height, width)`` draws the top camera
exactly as gym-aloha draws it for the observation.
"""

from __future__ import annotations

import collections
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from gym_aloha.constants import ASSETS_DIR
from lerobot.envs.configs import AlohaEnv

EPISODE_LENGTH = AlohaEnv.episode_length
"""Control steps of an episode (LeRobot's ``AlohaEnv.episode_length``)."""
FPS = AlohaEnv.fps
"""Control rate in Hz (LeRobot's ``AlohaEnv.fps``, gym-aloha's ``FPS``)."""
CAMERA = "top"
"""The camera LeRobot's ALOHA env observes (``observation.images.top``)."""
IMAGE_SIZE = (AlohaEnv.observation_height, AlohaEnv.observation_width)
"""(height, width) of gym-aloha's observed image, 480x640."""
SIZE_FLAGS = ("--env.observation_height", "--env.observation_width")
"""The ``lerobot-eval`` flags of LeRobot's ``AlohaEnv`` fields that set the observed image's (height, width)."""


def size_flags(height: int, width: int) -> list[str]:
    """``lerobot-eval`` arguments asking LeRobot's ``AlohaEnv`` for an observed image of ``height`` x ``width``."""
    return [f"{flag}={value}" for flag, value in zip(SIZE_FLAGS, (height, width), strict=True)]


@dataclass(frozen=True)
class AlohaTask:
    """One gym-aloha task."""

    gym_id: str
    """Gym id without the ``gym_aloha/`` prefix, the value of ``--env.task``."""
    name: str
    """gym-aloha's task name (``gym_aloha.env.AlohaEnv(task=...)``), which also names its MJCF files."""
    description: str
    """Language description, the dataset's ``task`` column."""

    @property
    def mjcf(self) -> Path:
        """gym-aloha's joint-position model of the task (the one its env simulates)."""
        return ASSETS_DIR / f"bimanual_viperx_{self.name}.xml"

    @property
    def end_effector_mjcf(self) -> Path:
        """gym-aloha's end-effector model of the task (mocap bodies welded to the grippers)."""
        return ASSETS_DIR / f"bimanual_viperx_end_effector_{self.name}.xml"


TASKS = {
    task.gym_id: task
    for task in (
        AlohaTask("AlohaTransferCube-v0", "transfer_cube",
                  "Pick up the cube with the right arm and transfer it to the left arm."),
        AlohaTask("AlohaInsertion-v0", "insertion", "Insert the peg into the socket."),
    )
}
"""The ALOHA tasks by gym id."""


def get_task(name: str) -> AlohaTask:
    """The task of gym id ``name`` (``gym_aloha/`` prefix optional); ``ValueError`` naming the known ones if none."""
    task = TASKS.get(name.removeprefix("gym_aloha/"))
    if task is None:
        raise ValueError(f"unknown ALOHA task {name!r}; known: {', '.join(TASKS)}")
    return task


def env_config(name: str) -> AlohaEnv:
    """LeRobot's env config of the task (``--env.type=aloha --env.task=<name>``)."""
    return AlohaEnv(task=get_task(name).gym_id)


def make_env(name: str):
    """The task's gym env as ``lerobot-eval`` makes it (one env, before vectorisation)."""
    import gym_aloha  # noqa: F401  (registers the gym ids)
    import gymnasium as gym

    config = env_config(name)
    return gym.make(config.gym_id, disable_env_checker=config.disable_env_checker, **config.gym_kwargs)


def physics_of(env):
    """The dm_control ``Physics`` a gym-aloha env steps (the same object across resets)."""
    return env.unwrapped._env.physics


def render_top(env, height: int = IMAGE_SIZE[0], width: int = IMAGE_SIZE[1]) -> np.ndarray:
    """The top camera at the current state, drawn as gym-aloha draws its observation: uint8 (height, width, 3)."""
    return physics_of(env).render(height=height, width=width, camera_id=CAMERA)


def task_observation(task, physics, images: dict[str, np.ndarray]) -> collections.OrderedDict:
    """What gym-aloha's ``BimanualViperXTask.get_observation`` returns (``qpos``, ``qvel``, ``env_state``, then
    ``images``), with ``images`` in place of its three camera renders."""
    obs = collections.OrderedDict(qpos=task.get_qpos(physics), qvel=task.get_qvel(physics),
                                  env_state=task.get_env_state(physics))
    obs["images"] = images
    return obs


@contextmanager
def without_rendering(env) -> Iterator[None]:
    """Inside, the env's ``reset``/``step`` render no camera (``obs["pixels"]["top"]`` is empty); all else is the
    env's own. The task's ``get_observation`` is shadowed on the task instance and restored on exit."""
    task = env.unwrapped._env.task
    if "get_observation" in vars(task):
        raise RuntimeError("without_rendering() is already active on this env")
    task.get_observation = lambda physics: task_observation(task, physics, {CAMERA: np.zeros((0, 0, 3), np.uint8)})
    try:
        yield
    finally:
        del task.get_observation
