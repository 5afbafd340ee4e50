"""hemidiff-demos SIGKILLed at random moments and resumed keeps every saved episode exactly once and ends with
the requested count."""

import contextlib
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import bounded
import gym_bimanual  # noqa: F401
import gymnasium as gym
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_hemidiff.dataset_writer import DemoWriter

EPISODES = 4
KILLS = 4
"""Kill 0 lands around the dataset's creation, odd kills while an episode is saved, even kills anywhere."""
ENV = {**os.environ, "MUJOCO_GL": "egl", "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"}


def start(root: Path, log: Path) -> contextlib.AbstractContextManager[subprocess.Popen]:
    """hemidiff-demos started, killed (with what it started) when the block is left."""
    cmd = [Path(sys.executable).parent / "hemidiff-demos", "--task", "LiftTray-v0", "--episodes", str(EPISODES),
           "--root", str(root), "--modalities"]
    return bounded.started(cmd, stdout=subprocess.DEVNULL, stderr=log.open("w"), env=ENV)


def wait_for(predicate, proc: subprocess.Popen, timeout: float = 120.0) -> bool:
    """Poll until `predicate()` holds (True) or the process ends (False)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.02)
    raise TimeoutError("hemidiff-demos did not get going")


def files_state(root: Path) -> list:
    """(path, size, mtime) of every file of the dataset."""
    return sorted((str(p), p.stat().st_size, p.stat().st_mtime_ns) for p in root.rglob("*") if p.is_file())


def saved_seeds(root: Path) -> list:
    writer = DemoWriter(root, "local/LiftTray-v0", gym.make("gym_bimanual/LiftTray-v0", modalities=()))
    return [info.get("seed") for info in writer.saved_info]


@pytest.mark.slow
def test_random_sigkills_then_resume_keep_each_saved_episode_once(tmp_path):
    rng = random.Random(0)
    root, log = tmp_path / "ds", tmp_path / "stderr.txt"
    seeds: list = []
    for kill in range(KILLS):
        with start(root, log) as proc:
            if kill == 0:  # around the dataset's creation (it is created beside the root, then moved in place)
                started = wait_for(lambda: any(p.name.startswith(root.name) for p in tmp_path.iterdir()), proc)
                delay = rng.uniform(0.0, 0.5)
            elif kill % 2:  # while an episode is being saved: soon after a dataset file changes
                before = files_state(root)
                started = wait_for(lambda b=before: files_state(root) != b, proc)
                delay = rng.uniform(0.0, 0.1)
            else:  # anywhere while episodes are recorded and saved
                started = wait_for(lambda: "demos" in log.read_text(), proc)
                delay = rng.uniform(0.0, 1.2)
            if started:
                time.sleep(delay)
            if proc.poll() is not None:
                break
            proc.send_signal(signal.SIGKILL)
            proc.wait(timeout=30)
        if not root.exists():
            continue
        now = saved_seeds(root)
        assert now[: len(seeds)] == seeds, f"kill {kill} after {delay:.2f} s lost episodes: {seeds} -> {now}"
        seeds = now
    with start(root, log) as proc:
        assert proc.wait(timeout=200) == 0, log.read_text()[-3000:]

    seeds = saved_seeds(root)
    assert len(seeds) == EPISODES and len(set(seeds)) == EPISODES and None not in seeds, seeds
    ds = LeRobotDataset("local/LiftTray-v0", root=root)
    assert ds.num_episodes == EPISODES
    episode_of_frame = ds.hf_dataset["episode_index"]
    assert sorted(set(int(e) for e in episode_of_frame)) == list(range(EPISODES))
    ds[len(ds) - 1]  # every frame reads back
