"""Scripted-expert demonstrations of a gym_bimanual task recorded as a local LeRobot dataset (`hemidiff-demos`).

    summary = run(DemosConfig(task="LiftTray-v0", episodes=50, root="data/lift_tray", modalities=["tactile"]))

Attempt ``k`` runs the expert from ``env.reset(seed=S + k)`` with its own generator seeded ``S + k``, so every
episode is reproducible from its seed. Only successful episodes are kept unless ``keep_failures``. The run stops when
the dataset holds ``episodes`` episodes (or after ``max_attempts``). Running again on the same ``root`` appends,
skipping seeds already saved or discarded; an interrupted run leaves the saved episodes intact
(``lerobot_hemidiff.dataset_writer``). Nothing is pushed to the Hub. ``modalities=[]`` records the robot state only.

``dino`` among the modalities (with ``dino_weights``) records ``observation.semantic`` from DINOv2 point features
(``lerobot_hemidiff.perception.dino``) instead of the simulator's segmentation: a new root first gets its PCA
projection, fitted on the first frame of the first 10 seeds and stored as ``meta/dino_projection.safetensors``; a
root that has one reuses it (other weights raise). The summary reports the network's cost per camera frame.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass

import numpy as np
from gym_bimanual import constants
from tqdm import tqdm


@dataclass
class DemosConfig:
    """What to record and where (`hemidiff-demos`'s options)."""

    task: str  # task id, e.g. LiftTray-v0 (the gym_bimanual/ prefix is optional)
    episodes: int  # episodes the dataset holds at the end
    root: str  # dataset directory (created, or appended to)
    repo_id: str | None = None  # stored in the metadata; default local/<task>
    modalities: list[str] | None = None  # sensor modalities; None: every one the env has; []: the state only
    cameras: tuple[str, ...] = constants.CAMERAS
    image_size: tuple[int, int] = constants.IMAGE_SIZE
    num_points: int = constants.NUM_POINTS
    workspace_box: list[float] | None = None  # X0 Y0 Z0 X1 Y1 Z1 (m); None: the environment's
    fps: float = constants.CONTROL_HZ
    environment_state: bool = False  # also record observation.environment_state, a copy of the robot state
    difficulty: str = "easy"  # easy, medium, hard, or a JSON dict of difficulty fields
    keep_failures: bool = False
    dino_weights: str | None = None
    dino_channels: int = 3
    dino_allow_download: bool = False
    seed: int = 0  # seed of the first attempt
    max_attempts: int | None = None  # new attempts at most; None: 3 x episodes

    def __post_init__(self) -> None:
        if self.episodes <= 0:
            raise ValueError(f"--episodes must be positive, got {self.episodes}")


class UnknownTaskError(ValueError):
    """A task id gym_bimanual does not register."""


def make_env(config: DemosConfig):
    """The task's env with the config's sensors (DINO features wrapped around it when asked)."""
    import gym_bimanual
    import gymnasium as gym

    name = config.task.removeprefix("gym_bimanual/")
    env_id = f"gym_bimanual/{name}"
    if env_id not in gym.registry:
        known = [f"{t}-v0" for t in gym_bimanual.TASKS]
        raise UnknownTaskError(f"unknown task {config.task!r}; known tasks: {known}")
    from lerobot_hemidiff.perception import dino

    dino.check_dataset_source(config.root, config.modalities or ())
    difficulty = json.loads(config.difficulty) if config.difficulty.lstrip().startswith("{") else config.difficulty
    box = config.workspace_box
    env = gym.make(
        env_id,
        **({"modalities": dino.env_modalities(config.modalities)} if config.modalities is not None else {}),
        cameras=tuple(config.cameras),
        image_size=tuple(config.image_size),
        num_points=config.num_points,
        control_hz=config.fps,
        environment_state=config.environment_state,
        **({"workspace_box": (tuple(box[:3]), tuple(box[3:]))} if box else {}),
        difficulty=difficulty,
    )
    modalities = config.modalities or ()
    return dino.wrap(env, modalities, config.dino_weights, config.root, config.dino_channels,
                     config.dino_allow_download)


def record_episode(env, writer, seed: int, task: str) -> dict:
    """Run the scripted expert from ``seed`` into the writer's current episode; returns the episode's info."""
    from gym_bimanual.scripted import make_expert

    expert = make_expert(env, np.random.default_rng(seed))
    expert.reset()
    obs, info = env.reset(seed=seed)
    steps = 0
    while True:
        action = expert(obs)
        writer.add_frame(obs, action, task)
        obs, _, terminated, truncated, info = env.step(action)
        steps += 1
        if terminated or truncated:
            return {
                "seed": seed,
                "success": bool(info["is_success"]),
                "steps": steps,
                "stage": int(info["stage"]),
            }


def run(config: DemosConfig) -> dict:
    """Record until the dataset holds ``config.episodes`` episodes; returns a summary."""
    from lerobot_hemidiff.dataset_writer import DemoWriter

    env = make_env(config)
    task = env.unwrapped.task_description
    repo_id = config.repo_id or f"local/{config.task.removeprefix('gym_bimanual/')}"
    writer = DemoWriter(config.root, repo_id, env)
    features = env if "dino" in (config.modalities or ()) else None
    if features is not None and features.projection is None:
        from lerobot_hemidiff.perception.dino import FIT_SEEDS, PROJECTION_FILE

        writer.add_file(PROJECTION_FILE, features.fit_projection(range(config.seed, config.seed + FIT_SEEDS)).save)
    done = {i["seed"] for i in writer.saved_info + writer.discarded_info if "seed" in i}
    max_attempts = config.max_attempts or 3 * config.episodes
    start = time.perf_counter()
    attempts = saved = successes = 0
    seed = config.seed
    bar = tqdm(
        total=config.episodes,
        initial=min(writer.num_episodes, config.episodes),
        desc=f"{config.task} demos",
    )
    try:
        while writer.num_episodes < config.episodes and attempts < max_attempts:
            if seed in done:
                seed += 1
                continue
            info = record_episode(env, writer, seed, task)
            attempts += 1
            successes += info["success"]
            if info["success"] or config.keep_failures:
                writer.save_episode(info)
                saved += 1
                bar.update(1)
            else:
                writer.discard_episode(info)
            bar.set_postfix(seed=seed, success=info["success"])
            seed += 1
    finally:
        writer.finalize()
        bar.close()
        env.close()
    elapsed = time.perf_counter() - start
    return {
        "task": config.task,
        "root": str(config.root),
        "episodes_in_dataset": writer.num_episodes,
        "saved_this_run": saved,
        "attempts_this_run": attempts,
        "expert_success_rate": round(successes / attempts, 3) if attempts else None,
        "seconds": round(elapsed, 2),
        "episodes_per_minute": round(60 * saved / elapsed, 2) if elapsed > 0 else None,
        **({"dino": features.cost()} if features is not None else {}),
    }
