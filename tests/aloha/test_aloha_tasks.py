"""The ALOHA tasks are named and built as lerobot-eval names and builds them; a bad name is an error naming the known
ones, which hemidiff-aloha-demos reports in one line with exit status 2."""

import numpy as np
import pytest
from gym_aloha.constants import DT
from gym_aloha.constants import FPS as GYM_ALOHA_FPS
from gym_aloha.utils import sample_box_pose, sample_insertion_pose
from lerobot.envs.configs import AlohaEnv

from lerobot_hemidiff.aloha import tasks
from lerobot_hemidiff.cli import aloha_demos

UNKNOWN = "unknown ALOHA task 'AlohaFoo-v0'; known: AlohaTransferCube-v0, AlohaInsertion-v0"


def test_an_unknown_task_is_an_error_naming_the_known_ones():
    with pytest.raises(ValueError, match=f"^{UNKNOWN}$"):
        tasks.get_task("AlohaFoo-v0")
    assert tasks.get_task("gym_aloha/AlohaInsertion-v0").name == "insertion"


def test_the_cli_reports_a_bad_task_or_count_in_one_line_with_status_2(tmp_path, capsys):
    base = ["--root", str(tmp_path / "ds"), "--repo-id", "local/x"]
    assert aloha_demos.main(["--task", "AlohaFoo-v0", "--num-episodes", "1", *base]) == 2
    assert capsys.readouterr().err == f"hemidiff-aloha-demos: {UNKNOWN}\n"
    assert aloha_demos.main(["--task", "AlohaInsertion-v0", "--num-episodes", "0", *base]) == 2
    assert capsys.readouterr().err == "hemidiff-aloha-demos: --num-episodes must be positive, got 0\n"
    assert not (tmp_path / "ds").exists()


def test_each_task_is_the_env_lerobot_eval_makes():
    assert tasks.EPISODE_LENGTH == AlohaEnv().episode_length == 400
    assert tasks.FPS == GYM_ALOHA_FPS == round(1 / DT) == 50
    for gym_id, task in tasks.TASKS.items():
        assert tasks.env_config(gym_id).gym_id == f"gym_aloha/{gym_id}"
        assert task.mjcf.exists() and task.end_effector_mjcf.exists()
        env = tasks.make_env(gym_id)
        assert env.unwrapped.task == task.name and env.spec.max_episode_steps == tasks.EPISODE_LENGTH
        assert set(env.observation_space.spaces) == {"pixels", "agent_pos"}


def test_a_seed_places_the_objects_as_gym_aloha_samples_them():
    cube, insertion = tasks.make_env("AlohaTransferCube-v0"), tasks.make_env("AlohaInsertion-v0")
    with tasks.without_rendering(cube), tasks.without_rendering(insertion):
        cube.reset(seed=3)
        insertion.reset(seed=3)
    assert np.allclose(tasks.physics_of(cube).named.data.qpos["red_box_joint"], sample_box_pose(3))
    peg, socket = sample_insertion_pose(3)
    assert np.allclose(tasks.physics_of(insertion).named.data.qpos["red_peg_joint"], peg)
    assert np.allclose(tasks.physics_of(insertion).named.data.qpos["blue_socket_joint"], socket)
