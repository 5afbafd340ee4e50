"""Scripted demonstrations of a gym-aloha task recorded as a local video LeRobot dataset (`hemidiff-aloha-demos`).

    summary = run(AlohaDemosConfig(task="AlohaTransferCube-v0", num_episodes=50, root="data/aloha_cube",
                                   repo_id="local/aloha_sim_transfer_cube_scripted"))

Attempts take the seeds ``S, S + 1, ...`` that the root has not tried yet; seed ``s`` runs the scripted expert
(``lerobot_hemidiff.aloha.scripted``) from ``env.reset(seed=s)`` with its own generator seeded ``s``, so a seed places
the objects as it does in lerobot-eval. The env steps without
gym-aloha's three renders; the top camera is drawn once per step as gym-aloha draws it, at ``image_size`` (at
480x640 exactly the image lerobot-eval's env returns). An episode ends ``AFTER_SUCCESS`` steps after the first success
or after ``max_steps``. Successful episodes are saved, failed ones only with ``keep_failures``; the run stops when the
dataset holds ``num_episodes`` episodes or after ``max_attempts`` new attempts.

The dataset is laid out as the hub's ALOHA sim datasets: ``observation.images.top`` video (H, W, 3),
``observation.state`` (= ``agent_pos``) and ``action`` float32 (14,) named as ``gym_aloha.constants.JOINTS``, 50 fps,
robot type ``aloha``, the task's description in the ``task`` column; the keys are those LeRobot's ``AlohaEnv`` maps
the env's observation to. It is written with LeRobot's own ``LeRobotDataset.create(..., use_videos=True)``. Running
again on the same root appends (``LeRobotDataset.resume``), skipping the seeds listed in ``meta/aloha_demos.json``.
The dataset is finalised when the run ends, also on an exception or Ctrl-C; a run killed outright leaves the
episodes of that run unreadable (LeRobot's writer completes its files only in ``finalize``). Nothing is pushed.
"""

from __future__ import annotations

import itertools
import json
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from gym_aloha.constants import JOINTS
from lerobot.utils.constants import ACTION
from tqdm import tqdm

from lerobot_hemidiff.aloha import scripted, tasks

AFTER_SUCCESS = 10
"""Steps recorded after the first success (0.2 s at 50 fps)."""
ROBOT_TYPE = "aloha"
"""``robot_type`` of the hub's ALOHA sim datasets."""
SEEDS_FILE = "meta/aloha_demos.json"
"""The task and the seeds a root's episodes were recorded from (saved) or discarded at."""


@dataclass
class AlohaDemosConfig:
    """What to record and where (`hemidiff-aloha-demos`'s options)."""

    task: str  # gym id, e.g. AlohaTransferCube-v0 (the gym_aloha/ prefix is optional)
    num_episodes: int  # episodes the dataset holds at the end
    root: str  # dataset directory (created, or appended to)
    repo_id: str  # dataset repo id stored in the metadata
    seed: int = 0  # seed of the first attempt
    image_size: tuple[int, int] = tasks.IMAGE_SIZE  # (height, width) of the recorded top camera
    keep_failures: bool = False  # also save episodes the expert failed
    max_steps: int = tasks.EPISODE_LENGTH  # steps per episode at most
    max_attempts: int | None = None  # new attempts at most; None: 3 x num_episodes

    def __post_init__(self) -> None:
        self.task = tasks.get_task(self.task).gym_id
        self.image_size = tuple(self.image_size)
        checks = {
            "--num-episodes": (self.num_episodes, self.num_episodes > 0),
            "--image-size": (list(self.image_size), len(self.image_size) == 2 and min(self.image_size) > 0),
            "--max-steps": (self.max_steps, self.max_steps > 0),
            "--max-attempts": (self.max_attempts, self.max_attempts is None or self.max_attempts > 0),
        }
        for flag, (value, ok) in checks.items():
            if not ok:
                raise ValueError(f"{flag} must be positive, got {value}")


class RootError(ValueError):
    """The root holds something this recording cannot append to."""


def dataset_keys(task: str) -> tuple[str, str]:
    """Dataset keys of the top camera and of ``agent_pos``: LeRobot's ``AlohaEnv.features_map``."""
    keys = tasks.env_config(task).features_map
    return keys[f"pixels/{tasks.CAMERA}"], keys["agent_pos"]


def dataset_features(task: str, image_size: tuple[int, int]) -> dict[str, dict]:
    """LeRobot features of the recording."""
    image_key, state_key = dataset_keys(task)
    joints = {"dtype": "float32", "shape": (len(JOINTS),), "names": list(JOINTS)}
    return {
        image_key: {"dtype": "video", "shape": (*image_size, 3), "names": ["height", "width", "channels"]},
        state_key: joints,
        ACTION: dict(joints),
    }


def _comparable(features: dict) -> dict:
    return {k: (v["dtype"], list(v["shape"])) for k, v in features.items()}


def open_dataset(config: AlohaDemosConfig, features: dict):
    """The root's dataset to append to, or a new one; and the seeds it records (``SEEDS_FILE``)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = Path(config.root)
    seeds = {"task": config.task, "saved": [], "discarded": []}
    if (root / "meta" / "info.json").exists():
        info = json.loads((root / "meta" / "info.json").read_text())
        stored = {k: v for k, v in info["features"].items() if k in features}
        if info["fps"] != tasks.FPS or _comparable(stored) != _comparable(features):
            raise RootError(
                f"{root} holds a dataset with features {_comparable(stored)} at {info['fps']} fps, not "
                f"{_comparable(features)} at {tasks.FPS} fps; use another --root or the same --image-size"
            )
        if (root / SEEDS_FILE).exists():
            seeds = json.loads((root / SEEDS_FILE).read_text())
        if seeds["task"] != config.task:
            raise RootError(f"{root} holds {seeds['task']} demonstrations, not {config.task}; use another --root")
        return LeRobotDataset.resume(config.repo_id, root=root), seeds
    if root.exists():
        if any(root.iterdir()):
            raise RootError(f"{root} exists, is not empty and holds no LeRobot dataset; use another --root")
        root.rmdir()  # LeRobot creates the root itself
    dataset = LeRobotDataset.create(config.repo_id, tasks.FPS, features, root=root, robot_type=ROBOT_TYPE,
                                    use_videos=True)
    return dataset, seeds


def record_episode(env, dataset, config: AlohaDemosConfig, seed: int) -> dict:
    """Run the expert from ``seed`` into the dataset's episode buffer; returns the episode's info."""
    image_key, state_key = dataset_keys(config.task)
    expert = scripted.make_expert(config.task, env, np.random.default_rng(seed))
    description = tasks.get_task(config.task).description
    steps, success = 0, False
    for step in scripted.episode(env, expert, seed, config.max_steps, AFTER_SUCCESS, config.image_size):
        dataset.add_frame({
            image_key: step.obs["pixels"][tasks.CAMERA],
            state_key: np.asarray(step.obs["agent_pos"], dtype=np.float32),
            ACTION: step.action,
            "task": description,
        })
        steps, success = steps + 1, success or step.success
    return {"seed": seed, "success": success, "steps": steps}


def run(config: AlohaDemosConfig) -> dict:
    """Record until the dataset holds ``config.num_episodes`` episodes; returns a summary."""
    dataset, seeds = open_dataset(config, dataset_features(config.task, config.image_size))
    env = tasks.make_env(config.task)
    tried = set(seeds["saved"]) | set(seeds["discarded"])
    fresh = (seed for seed in itertools.count(config.seed) if seed not in tried)
    attempts: list[dict] = []  # the info of each episode this run recorded
    start = time.perf_counter()
    bar = tqdm(total=config.num_episodes, initial=min(dataset.num_episodes, config.num_episodes),
               desc=f"{config.task} demos")
    try:
        for seed in itertools.islice(fresh, config.max_attempts or 3 * config.num_episodes):
            if dataset.num_episodes >= config.num_episodes:
                break
            info = record_episode(env, dataset, config, seed)
            info["saved"] = info["success"] or config.keep_failures
            if info["saved"]:
                dataset.save_episode()
            else:
                dataset.clear_episode_buffer()
            seeds["saved" if info["saved"] else "discarded"].append(seed)
            attempts.append(info)
            bar.update(int(info["saved"]))
            bar.set_postfix(seed=seed, success=info["success"])
    finally:
        dataset.clear_episode_buffer()
        dataset.finalize()
        shutil.rmtree(Path(config.root) / "images", ignore_errors=True)  # LeRobot's frames before encoding
        (Path(config.root) / SEEDS_FILE).write_text(json.dumps(seeds, indent=1))
        bar.close()
        env.close()
    elapsed = time.perf_counter() - start
    successes, frames = sum(i["success"] for i in attempts), sum(i["steps"] for i in attempts)
    return {
        "task": config.task,
        "root": str(config.root),
        "episodes_in_dataset": dataset.num_episodes,
        "saved_this_run": sum(i["saved"] for i in attempts),
        "attempts_this_run": len(attempts),
        "failed_this_run": len(attempts) - successes,
        "expert_success_rate": round(successes / len(attempts), 3) if attempts else None,
        "seconds": round(elapsed, 2),
        "seconds_per_frame": round(elapsed / frames, 4) if frames else None,
    }
