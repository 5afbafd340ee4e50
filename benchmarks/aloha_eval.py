"""`lerobot-eval` (LeRobot's own script and env config) with gym-aloha drawing only the camera LeRobot observes, at the
size LeRobot's env config asks for.

Run as `python -m benchmarks.aloha_eval <lerobot-eval arguments>`. Two things differ from plain lerobot-eval, both
inside gym-aloha's env, none in the policy or LeRobot's loop:

- gym-aloha's task renders three 480x640 cameras (`top`, `angle`, `front_close`) on every reset and step, and its
  `AlohaEnv` returns only `top`: here the task renders `top` alone. At 480x640 everything the env returns (image,
  `agent_pos`, reward, success) is the same, which tests/aloha/test_observed_camera.py checks step by step.
- LeRobot's `AlohaEnv` config has `observation_height` / `observation_width`, but gym-aloha 0.1.5 renders 480x640
  whatever they say and LeRobot does not pass them to it: here `top` is rendered at that size (as
  `hemidiff-aloha-demos --image-size H W` records it), and the env's observation space says so.
"""

from __future__ import annotations

import collections
import runpy
import sys
from collections.abc import Callable

from gym_aloha.tasks.sim import BimanualViperXTask
from lerobot.envs.configs import AlohaEnv

from lerobot_hemidiff.aloha.tasks import CAMERA, IMAGE_SIZE, SIZE_FLAGS, task_observation


def observation_size(argv: list[str]) -> tuple[int, int]:
    """(height, width) that `argv`'s `SIZE_FLAGS` (`--env.observation_height=H`, `..._width=W`) ask for; 480x640."""
    size = list(IMAGE_SIZE)
    for arg in argv:
        flag, _, value = arg.partition("=")
        if flag in SIZE_FLAGS:
            size[SIZE_FLAGS.index(flag)] = int(value)
    return size[0], size[1]


def observed_camera_only(size: tuple[int, int] = IMAGE_SIZE) -> Callable:
    """`BimanualViperXTask.get_observation` with only the camera `AlohaEnv` returns, rendered at `size`."""

    def get_observation(self: BimanualViperXTask, physics) -> collections.OrderedDict:
        top = physics.render(height=size[0], width=size[1], camera_id=CAMERA)
        return task_observation(self, physics, {CAMERA: top})

    return get_observation


def with_observation_size(gym_kwargs: property) -> property:
    """LeRobot's `AlohaEnv.gym_kwargs` plus the config's observation size, which gym-aloha's env takes."""
    return property(lambda self: {**gym_kwargs.fget(self), "observation_height": self.observation_height,
                                  "observation_width": self.observation_width})


def main() -> None:
    BimanualViperXTask.get_observation = observed_camera_only(observation_size(sys.argv[1:]))
    AlohaEnv.gym_kwargs = with_observation_size(AlohaEnv.gym_kwargs)
    runpy.run_module("lerobot.scripts.lerobot_eval", run_name="__main__", alter_sys=True)


if __name__ == "__main__":
    main()
