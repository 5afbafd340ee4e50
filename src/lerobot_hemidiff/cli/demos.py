"""hemidiff-demos: record scripted-expert demonstrations of a gym_bimanual task as a local LeRobot dataset.

    hemidiff-demos --task LiftTray-v0 --episodes 50 --root data/lift_tray \\
        [--modalities rgb pointcloud tactile semantic] [--cameras top left_wrist right_wrist] \\
        [--difficulty easy|medium|hard|'{"field": value}'] [--keep-failures] [--seed 0]

Attempt ``k`` runs the expert from ``env.reset(seed=S + k)`` with its own generator seeded ``S + k``, so every
episode is reproducible from its seed. Only successful episodes are kept unless ``--keep-failures``. The run
stops when the dataset holds ``--episodes`` episodes (or after ``--max-attempts``). Running again on the same
``--root`` appends, skipping seeds already saved or discarded; an interrupted run leaves the saved episodes
intact (``lerobot_hemidiff.dataset_writer``). Nothing is pushed to the Hub. ``--modalities`` with no values
records the robot state only.

``--modalities ... dino --dino-weights DIR_OR_HUB_ID`` records ``observation.semantic`` from DINOv2 point features
(``lerobot_hemidiff.perception.dino``) instead of the simulator's segmentation: a new root first gets its PCA
projection, fitted on the first frame of the first 10 seeds and stored as ``meta/dino_projection.safetensors``; a
root that has one reuses it (other weights raise). The summary reports the network's cost per camera frame.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from gym_bimanual import constants
from tqdm import tqdm


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="hemidiff-demos", description=__doc__.split("\n")[0])
    p.add_argument(
        "--task",
        required=True,
        help="task id, e.g. LiftTray-v0 (the gym_bimanual/ prefix is optional)",
    )
    p.add_argument(
        "--episodes",
        type=int,
        required=True,
        help="episodes the dataset should hold at the end",
    )
    p.add_argument("--root", required=True, help="dataset directory (created, or appended to)")
    p.add_argument(
        "--repo-id",
        default=None,
        help="dataset repo id stored in the metadata (default local/<task>)",
    )
    p.add_argument(
        "--modalities", nargs="*", default=None, help="sensor modalities to record (default: every one the env has)"
    )
    p.add_argument("--cameras", nargs="+", default=list(constants.CAMERAS))
    p.add_argument("--image-size", nargs=2, type=int, default=list(constants.IMAGE_SIZE), metavar=("H", "W"))
    p.add_argument("--num-points", type=int, default=constants.NUM_POINTS)
    p.add_argument(
        "--workspace-box",
        nargs=6,
        type=float,
        default=None,
        metavar=("X0", "Y0", "Z0", "X1", "Y1", "Z1"),
        help="point-cloud crop box in metres (default: the environment's, which keeps the table top)",
    )
    p.add_argument("--fps", type=float, default=constants.CONTROL_HZ, help="control rate (Hz)")
    p.add_argument(
        "--environment-state",
        action="store_true",
        help="also record observation.environment_state, a copy of the robot state (the input LeRobot's diffusion "
        "needs to train on the state alone)",
    )
    p.add_argument(
        "--difficulty",
        default="easy",
        help="easy, medium, hard, or a JSON dict of difficulty fields",
    )
    p.add_argument(
        "--keep-failures",
        action="store_true",
        help="also save episodes where the expert failed",
    )
    p.add_argument(
        "--dino-weights",
        default=None,
        help="with --modalities ... dino: DINOv2 weights, a local directory or hub id (default: those of the root's "
        "projection)",
    )
    p.add_argument("--dino-channels", type=int, default=3, help="PCA channels per point kept from the DINO features")
    p.add_argument(
        "--dino-allow-download", action="store_true", help="let a hub id download (default: local cache only)"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the first attempt")
    p.add_argument(
        "--max-attempts",
        type=int,
        default=None,
        help="give up after this many new attempts (3x)",
    )
    args = p.parse_args(argv)
    if args.episodes <= 0:
        p.error(f"--episodes must be positive, got {args.episodes}")
    return args


def make_env(args: argparse.Namespace):
    import gym_bimanual
    import gymnasium as gym

    name = args.task.removeprefix("gym_bimanual/")
    env_id = f"gym_bimanual/{name}"
    if env_id not in gym.registry:
        known = [f"{t}-v0" for t in gym_bimanual.TASKS]
        raise SystemExit(f"hemidiff-demos: unknown task {args.task!r}; known tasks: {known}")
    from lerobot_hemidiff.perception import dino

    dino.check_dataset_source(args.root, args.modalities or ())
    difficulty = json.loads(args.difficulty) if args.difficulty.lstrip().startswith("{") else args.difficulty
    env = gym.make(
        env_id,
        **({"modalities": dino.env_modalities(args.modalities)} if args.modalities is not None else {}),
        cameras=tuple(args.cameras),
        image_size=tuple(args.image_size),
        num_points=args.num_points,
        control_hz=args.fps,
        environment_state=args.environment_state,
        **({"workspace_box": (tuple(args.workspace_box[:3]), tuple(args.workspace_box[3:]))} if args.workspace_box else {}),
        difficulty=difficulty,
    )
    modalities = args.modalities or ()
    return dino.wrap(env, modalities, args.dino_weights, args.root, args.dino_channels, args.dino_allow_download)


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


def run(args: argparse.Namespace) -> dict:
    """Record until the dataset holds ``args.episodes`` episodes; returns a summary."""
    from lerobot_hemidiff.dataset_writer import DemoWriter

    env = make_env(args)
    task = env.unwrapped.task_description
    repo_id = args.repo_id or f"local/{args.task.removeprefix('gym_bimanual/')}"
    writer = DemoWriter(args.root, repo_id, env)
    features = env if "dino" in (args.modalities or ()) else None
    if features is not None and features.projection is None:
        from lerobot_hemidiff.perception.dino import FIT_SEEDS, PROJECTION_FILE

        writer.add_file(PROJECTION_FILE, features.fit_projection(range(args.seed, args.seed + FIT_SEEDS)).save)
    done = {i["seed"] for i in writer.saved_info + writer.discarded_info if "seed" in i}
    max_attempts = args.max_attempts or 3 * args.episodes
    start = time.perf_counter()
    attempts = saved = successes = 0
    seed = args.seed
    bar = tqdm(
        total=args.episodes,
        initial=min(writer.num_episodes, args.episodes),
        desc=f"{args.task} demos",
    )
    try:
        while writer.num_episodes < args.episodes and attempts < max_attempts:
            if seed in done:
                seed += 1
                continue
            info = record_episode(env, writer, seed, task)
            attempts += 1
            successes += info["success"]
            if info["success"] or args.keep_failures:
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
        "task": args.task,
        "root": str(args.root),
        "episodes_in_dataset": writer.num_episodes,
        "saved_this_run": saved,
        "attempts_this_run": attempts,
        "expert_success_rate": round(successes / attempts, 3) if attempts else None,
        "seconds": round(elapsed, 2),
        "episodes_per_minute": round(60 * saved / elapsed, 2) if elapsed > 0 else None,
        **({"dino": features.cost()} if features is not None else {}),
    }


def main(argv: list[str] | None = None) -> int:
    """Console entry point ``hemidiff-demos``."""
    args = parse_args(argv)
    summary = run(args)
    print(json.dumps(summary))
    if summary["episodes_in_dataset"] < args.episodes:
        print(
            f"hemidiff-demos: only {summary['episodes_in_dataset']} of {args.episodes} episodes after "
            f"{summary['attempts_this_run']} attempts (raise --max-attempts or use --keep-failures)"
        )
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
