"""hemidiff-record end to end: virtual GELLO demos into a LeRobotDataset that loads, survives kills, appends."""

import contextlib
import os
import signal
import subprocess
import sys
from pathlib import Path

import bounded
import numpy as np
import pytest
from gym_bimanual.robot import HOME_QPOS
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_hemidiff.workflows.record import RecordConfig, ScriptedControls, record
from lerobot_hemidiff.dataset_writer import DemoWriter

REPO = "local/gym_bimanual_teleop"
SMALL = {"image_size": [48, 64], "num_points": 64}


def load(root: Path) -> LeRobotDataset:
    return LeRobotDataset(REPO, root=root)


def test_two_virtual_gello_episodes_with_every_modality_load(tmp_path):
    root = tmp_path / "ds"
    assert record(RecordConfig(root=root, num_episodes=2, controls="auto", **SMALL)) == 2
    ds = load(root)
    assert ds.num_episodes == 2
    item = ds[0]
    expected = {
        "observation.state": (14,),
        "observation.images.top": (3, 48, 64),
        "observation.images.left_wrist": (3, 48, 64),
        "observation.images.right_wrist": (3, 48, 64),
        "observation.pointcloud": (64, 6),
        "observation.tactile": (16, 16, 4),
        "observation.semantic": (64, 6),
        "action": (14,),
    }
    assert {k: tuple(item[k].shape) for k in expected} == expected
    assert item["task"].startswith("Grasp both handles of the tray")
    actions = np.stack([ds[i]["action"].numpy() for i in range(len(ds))])
    states = np.stack([ds[i]["observation.state"].numpy() for i in range(len(ds))])
    assert np.isfinite(actions).all() and actions[:, [6, 13]].min() >= 0 and actions[:, [6, 13]].max() <= 1
    # the leader drove the follower: each next state moves toward the action sent
    assert np.abs(actions[:-1] - states[1:]).mean() < np.abs(actions[:-1] - states[:-1]).mean()
    infos = DemoWriter(root, REPO, _state_env()).saved_info
    assert [i["success"] for i in infos] == [True, True] and infos[0]["source"] == "virtual_gello"


def _state_env():
    import gym_bimanual  # noqa: F401
    import gymnasium as gym

    return gym.make("gym_bimanual/LiftTray-v0", modalities=())


def test_rerecord_discard_quit_and_append(tmp_path):
    root = tmp_path / "ds"
    cfg = RecordConfig(root=root, num_episodes=5, modalities=[], controls="keyboard")
    keys = ["start", None, None, "rerecord", None, None, None, "save", "start", None, "discard", "quit"]
    assert record(cfg, controls=ScriptedControls(keys)) == 1
    ds = load(root)
    assert (ds.num_episodes, len(ds)) == (1, 3)  # the re-recorded attempt's 3 steps, not the first attempt's 2
    writer = DemoWriter(root, REPO, _state_env())
    assert [i["seed"] for i in writer.saved_info] == [1] and [i["seed"] for i in writer.discarded_info] == [0, 2]
    writer.finalize()

    # a second session on the same root appends, continuing the seeds
    assert record(RecordConfig(root=root, num_episodes=1, modalities=[], controls="auto")) == 1
    assert load(root).num_episodes == 2
    assert [i["seed"] for i in DemoWriter(root, REPO, _state_env()).saved_info] == [1, 3]


RECORDER_STEPS = 60
"""Steps per recorded episode: long enough that a signal sent when episode 2 starts lands inside it, even when the
test reads the recorder's output seconds late on a loaded machine."""


def _start_recorder(root: Path, trajectory: Path, episodes: int = 3) -> contextlib.AbstractContextManager:
    """The recorder started (a `Popen`), killed with what it started when the block is left."""
    cmd = [
        sys.executable, "-m", "lerobot_hemidiff.cli.record", f"--root={root}", f"--num_episodes={episodes}",
        "--controls=auto", "--save_failed=true", f"--source={trajectory}", f"--max_steps={RECORDER_STEPS}",
        "--modalities=[rgb,tactile]", "--cameras=[top]", "--image_size=[48,64]",
    ]  # fmt: skip
    # A test run started in the background (nohup, `&`) inherits SIGINT ignored, and Python then keeps ignoring it:
    # restore the default so the child gets KeyboardInterrupt like a recorder started from a terminal.
    return bounded.started(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=os.environ.copy(),
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),  # noqa: PLW1509 (single-threaded child set-up)
    )


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGINT])
def test_killing_the_recorder_in_the_third_episode_keeps_the_first_two(tmp_path, sig):
    trajectory = tmp_path / "hold.npy"
    np.save(trajectory, np.tile(HOME_QPOS, (4, 1)))  # a replayed operator holding the start pose
    root = tmp_path / "ds"
    lines = []
    with _start_recorder(root, trajectory) as proc:
        for line in proc.stdout:
            lines.append(line)
            if "Recording episode 2" in line:
                proc.send_signal(sig)
                break
        code = proc.wait(timeout=120)
    assert any("Saved episode 1 " in line for line in lines), "".join(lines[-20:])
    assert code == (-signal.SIGKILL if sig == signal.SIGKILL else 130)
    ds = load(root)
    assert (ds.num_episodes, len(ds)) == (2, 2 * RECORDER_STEPS)
    assert tuple(ds[2 * RECORDER_STEPS - 1]["observation.images.top"].shape) == (3, 48, 64)

    if sig == signal.SIGINT:
        return
    # the next run appends to the two intact episodes
    with _start_recorder(root, trajectory, episodes=1) as proc:
        out, _ = proc.communicate(timeout=150)
    assert proc.returncode == 0, out[-3000:]
    assert load(root).num_episodes == 3


@pytest.mark.slow
@pytest.mark.timeout(300)  # above its CLI run's own limit
def test_recorded_dataset_trains_with_lerobot_diffusion(tmp_path):
    """lerobot's diffusion needs an image or environment state, so the tiny config has one small camera."""
    root = tmp_path / "ds"
    cfg = RecordConfig(root=root, num_episodes=2, controls="auto", modalities=["rgb"], cameras=["top"], **SMALL)
    assert record(cfg) == 2
    out_dir = tmp_path / "train"
    cmd = [
        Path(sys.executable).parent / "lerobot-train", "--policy.type=diffusion", f"--dataset.repo_id={REPO}",
        f"--dataset.root={root}", "--policy.push_to_hub=false", "--policy.device=cpu",
        "--policy.pretrained_backbone_weights=null", "--policy.use_group_norm=true", "--policy.crop_shape=null",
        "--policy.down_dims=[16,32]", "--policy.horizon=8", "--policy.n_action_steps=4",
        "--policy.num_train_timesteps=10", "--steps=2", "--batch_size=4", "--num_workers=0", "--save_freq=2",
        "--log_freq=1", f"--output_dir={out_dir}", "--wandb.enable=false",
    ]  # fmt: skip
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "WANDB_MODE": "disabled"}
    result = bounded.run(cmd, env=env, timeout=240)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "step:2" in result.stdout + result.stderr
    assert (out_dir / "checkpoints" / "last" / "pretrained_model" / "model.safetensors").is_file()
