"""hemidiff-demos and the dataset writer: datasets load with LeRobotDataset, append, survive a crash."""

import json
import os
import sys

import bounded
import gymnasium as gym
import numpy as np
import pytest
import torch

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import gym_bimanual  # noqa: F401
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_hemidiff.cli.demos import main
from lerobot_hemidiff.dataset_writer import DemoWriter


def load(root, repo_id="local/LiftTray-v0"):
    return LeRobotDataset(repo_id, root=root)


def test_state_only_demos_load_with_the_documented_features(tmp_path, capsys):
    assert (
        main(
            [
                "--task",
                "LiftTray-v0",
                "--episodes",
                "2",
                "--root",
                str(tmp_path / "ds"),
                "--modalities",
            ]
        )
        == 0
    )
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["episodes_in_dataset"] == 2 and summary["expert_success_rate"] == 1.0
    ds = load(tmp_path / "ds")
    assert ds.num_episodes == 2 and ds.fps == 10
    assert {"observation.state", "action"} <= set(ds.features)
    assert not any(k.startswith("observation.images") for k in ds.features)
    item = ds[0]
    assert item["observation.state"].shape == (14,) and item["action"].shape == (14,)
    assert item["observation.state"].dtype == torch.float32
    assert "Grasp both handles" in item["task"]
    # actions are the expert's joint targets: within the action space
    space = gym.make("gym_bimanual/LiftTray-v0", modalities=()).action_space
    actions = torch.stack([ds[i]["action"] for i in range(len(ds))]).numpy()
    assert np.all(actions >= space.low - 1e-6) and np.all(actions <= space.high + 1e-6)


def test_all_modalities_are_written_with_their_shapes(tmp_path):
    root = tmp_path / "ds"
    args = ["--task", "LiftTray-v0", "--episodes", "1", "--root", str(root), "--cameras", "top", "left_wrist",
            "--image-size", "48", "64", "--num-points", "128"]  # fmt: skip
    assert main(args) == 0
    ds = load(root)
    shapes = {k: tuple(v["shape"]) for k, v in ds.features.items()}
    assert shapes["observation.images.top"] == (48, 64, 3) and ds.features["observation.images.top"]["dtype"] == "image"
    assert shapes["observation.images.left_wrist"] == (48, 64, 3)
    assert "observation.images.right_wrist" not in shapes
    assert shapes["observation.pointcloud"] == (128, 6)
    assert shapes["observation.tactile"] == (16, 16, 4)
    assert shapes["observation.semantic"] == (128, 6)
    item = ds[len(ds) // 2]
    assert item["observation.images.top"].shape == (3, 48, 64)
    assert item["observation.pointcloud"].shape == (128, 6) and item["observation.tactile"].shape == (16, 16, 4)
    tactile = torch.stack([ds[i]["observation.tactile"] for i in range(len(ds))])
    assert tactile.min() >= 0 and tactile.max() > 0  # the expert grasps the tray: the pads feel it


def test_rerun_appends_and_skips_seeds_already_done(tmp_path, capsys):
    root = str(tmp_path / "ds")
    assert (
        main(
            [
                "--task",
                "LiftTray-v0",
                "--episodes",
                "1",
                "--root",
                root,
                "--modalities",
                "--seed",
                "5",
            ]
        )
        == 0
    )
    assert (
        main(
            [
                "--task",
                "LiftTray-v0",
                "--episodes",
                "3",
                "--root",
                root,
                "--modalities",
                "--seed",
                "5",
            ]
        )
        == 0
    )
    writer = DemoWriter(root, "local/LiftTray-v0", gym.make("gym_bimanual/LiftTray-v0", modalities=()))
    assert [i["seed"] for i in writer.saved_info] == [5, 6, 7]
    assert load(root).num_episodes == 3


def test_options_that_do_not_match_the_existing_dataset_are_refused(tmp_path):
    root = str(tmp_path / "ds")
    assert main(["--task", "LiftTray-v0", "--episodes", "1", "--root", root, "--modalities"]) == 0
    with pytest.raises(ValueError, match="different features"):
        main(
            [
                "--task",
                "LiftTray-v0",
                "--episodes",
                "2",
                "--root",
                root,
                "--modalities",
                "tactile",
            ]
        )
    with pytest.raises(SystemExit, match="unknown task 'Juggle-v0'"):
        main(
            [
                "--task",
                "Juggle-v0",
                "--episodes",
                "1",
                "--root",
                str(tmp_path / "other"),
            ]
        )
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "notes.txt").write_text("x")
    with pytest.raises(ValueError, match="holds no LeRobot dataset"):
        main(
            [
                "--task",
                "LiftTray-v0",
                "--episodes",
                "1",
                "--root",
                str(tmp_path / "junk"),
                "--modalities",
            ]
        )


CRASH_SCRIPT = """
import os, sys
import gymnasium as gym, gym_bimanual
from lerobot_hemidiff.workflows.demos import record_episode
from lerobot_hemidiff.dataset_writer import DemoWriter
env = gym.make("gym_bimanual/LiftTray-v0", modalities=())
writer = DemoWriter(sys.argv[1], "local/LiftTray-v0", env)
for seed in (0, 1):
    writer.save_episode(record_episode(env, writer, seed, "lift"))
record_episode(env, writer, 2, "lift")
writer._dataset.save_episode()  # data and info.json written, files not finalised...
os._exit(3)                     # ...and the process dies (no finalize, no __del__)
"""


def test_a_crash_inside_a_save_never_corrupts_saved_episodes(tmp_path):
    root = tmp_path / "ds"
    env = {**os.environ, "MUJOCO_GL": "egl", "HF_HUB_OFFLINE": "1"}
    result = bounded.run([sys.executable, "-c", CRASH_SCRIPT, str(root)], env=env, timeout=180)
    assert result.returncode == 3, result.stderr[-2000:]
    assert json.loads((root / "meta" / "info.json").read_text())["total_episodes"] == 3  # the torn state
    writer = DemoWriter(root, "local/LiftTray-v0", gym.make("gym_bimanual/LiftTray-v0", modalities=()))
    assert writer.num_episodes == 2 and [i["seed"] for i in writer.saved_info] == [0, 1]
    ds = load(root)
    assert ds.num_episodes == 2 and len(ds) == sum(i["steps"] for i in writer.saved_info)
    ds[len(ds) - 1]  # every saved frame reads back
    # and recording goes on from there
    assert (
        main(
            [
                "--task",
                "LiftTray-v0",
                "--episodes",
                "3",
                "--root",
                str(root),
                "--modalities",
            ]
        )
        == 0
    )
    assert load(root).num_episodes == 3


@pytest.mark.slow
def test_lerobot_train_reads_a_cli_dataset(tmp_path):
    root = tmp_path / "ds"
    args = ["--task", "LiftTray-v0", "--episodes", "2", "--root", str(root), "--modalities", "rgb", "pointcloud",
            "tactile", "--cameras", "top", "--image-size", "48", "64", "--num-points", "64"]  # fmt: skip
    assert main(args) == 0
    train = [
        os.path.join(os.path.dirname(sys.executable), "lerobot-train"),
        "--dataset.repo_id=local/LiftTray-v0",
        f"--dataset.root={root}",
        "--policy.type=diffusion",
        "--policy.device=cpu",
        "--policy.push_to_hub=false",
        "--policy.pretrained_backbone_weights=null",
        "--policy.use_group_norm=true",
        "--policy.crop_shape=null",
        "--policy.down_dims=[16,32]",
        "--policy.horizon=8",
        "--policy.n_action_steps=4",
        "--steps=1",
        "--batch_size=2",
        "--num_workers=0",
        "--save_checkpoint=false",
        "--wandb.enable=false",
        f"--output_dir={tmp_path / 'train'}",
    ]
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"}
    result = bounded.run(train, env=env, timeout=200)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "dataset.num_episodes=2" in result.stderr + result.stdout
    assert "End of training" in result.stderr + result.stdout


def test_episodes_appended_by_another_tool_are_kept(tmp_path):
    root = tmp_path / "ds"
    assert main(["--task", "LiftTray-v0", "--episodes", "1", "--root", str(root), "--modalities"]) == 0
    foreign = LeRobotDataset.resume("local/LiftTray-v0", root=root)  # e.g. lerobot's own tools
    for t in range(3):
        foreign.add_frame(
            {"observation.state": np.full(14, t, np.float32), "action": np.zeros(14, np.float32), "task": "x"}
        )
    foreign.save_episode()
    foreign.finalize()
    writer = DemoWriter(root, "local/LiftTray-v0", gym.make("gym_bimanual/LiftTray-v0", modalities=()))
    assert writer.num_episodes == 2 and writer.saved_info[0]["seed"] == 0 and writer.saved_info[1] == {}
    assert load(root).num_episodes == 2
