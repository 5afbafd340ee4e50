"""`lerobot-eval` (LeRobot's own script and env config) with gym-aloha drawing only the camera LeRobot observes.

gym-aloha's task renders three 480x640 cameras (`top`, `angle`, `front_close`) on every reset and step, and its
`AlohaEnv` returns only `top`: two thirds of an evaluation's time go to images nobody reads. Run as
`python -m benchmarks.aloha_eval <lerobot-eval arguments>`, the task renders `top` alone; everything the env returns
(image, `agent_pos`, reward, success) is the same, which tests/aloha/test_observed_camera.py checks step by step.
"""

from __future__ import annotations

import collections
import runpy

from gym_aloha.tasks.sim import BimanualViperXTask

from lerobot_hemidiff.aloha.tasks import CAMERA, IMAGE_SIZE


def observed_camera_only(self: BimanualViperXTask, physics) -> collections.OrderedDict:
    """`BimanualViperXTask.get_observation` with only the camera `AlohaEnv` returns."""
    obs = collections.OrderedDict(
        qpos=self.get_qpos(physics), qvel=self.get_qvel(physics), env_state=self.get_env_state(physics)
    )
    obs["images"] = {CAMERA: physics.render(height=IMAGE_SIZE[0], width=IMAGE_SIZE[1], camera_id=CAMERA)}
    return obs


def main() -> None:
    BimanualViperXTask.get_observation = observed_camera_only
    runpy.run_module("lerobot.scripts.lerobot_eval", run_name="__main__", alter_sys=True)


if __name__ == "__main__":
    main()
