"""Control-step cost of the gym_bimanual envs per sensor configuration, and demo recording throughput.

Run from the repository root:

    MUJOCO_GL=egl .venv/bin/python benchmarks/env_speed.py --steps 40 --demo-episodes 3

For each configuration, the LiftTray scripted expert drives the env for ``--steps`` control steps (10 Hz, 50
physics steps each); the time per ``env.step`` is split into the observation (``SensorSuite.observe``) and the
rest (physics, control ramp, task evaluation). Wall time and this process's CPU time (all its threads, the
software renderer's included) are both reported: on a shared machine the wall time grows with the load of other
processes, the CPU time much less. Then ``hemidiff-demos`` records ``--demo-episodes`` episodes per
configuration into a temporary dataset: episodes per minute (expert + env + writing the LeRobot dataset). Writes
``benchmarks/results/env_speed.json`` and ``.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import gym_bimanual  # noqa: F401
import gymnasium as gym
import numpy as np
from gym_bimanual.scripted import make_expert

RESULTS = Path(__file__).parent / "results"
CONFIGS = {
    "state only": (),
    "rgb (3 cams)": ("rgb",),
    "rgb + pointcloud + tactile": ("rgb", "pointcloud", "tactile"),
    "all (rgb, pointcloud, tactile, semantic)": (
        "rgb",
        "pointcloud",
        "tactile",
        "semantic",
    ),
}


def step_cost(modalities: tuple[str, ...], steps: int) -> dict:
    env = gym.make("gym_bimanual/LiftTray-v0", modalities=modalities)
    task = env.unwrapped
    observe_s = []
    if task.sensors is not None:
        observe = task.sensors.observe

        def timed_observe(*args, **kwargs):
            start = time.perf_counter()
            out = observe(*args, **kwargs)
            observe_s.append(time.perf_counter() - start)
            return out

        task.sensors.observe = timed_observe
    step_s, cpu_s, seed = [], [], 0
    obs, _ = env.reset(seed=seed)
    expert = make_expert(env, np.random.default_rng(seed))
    expert.reset()
    while len(step_s) < steps:
        action = expert(obs)
        start, cpu_start = time.perf_counter(), time.process_time()
        obs, _, terminated, truncated, _ = env.step(action)
        step_s.append(time.perf_counter() - start)
        cpu_s.append(time.process_time() - cpu_start)
        if terminated or truncated:
            seed += 1
            obs, _ = env.reset(seed=seed)
            expert = make_expert(env, np.random.default_rng(seed))
            expert.reset()
    env.close()
    step_ms = 1000 * np.asarray(step_s)
    obs_ms = 1000 * np.asarray(observe_s[-steps:]) if observe_s else np.zeros(1)
    return {
        "step_ms_mean": round(float(step_ms.mean()), 1),
        "step_ms_median": round(float(np.median(step_ms)), 1),
        "step_cpu_ms_median": round(float(1000 * np.median(cpu_s)), 1),
        "observe_ms_median": round(float(np.median(obs_ms)), 1),
        "steps_per_s": round(float(1000 / step_ms.mean()), 1),
    }


def demo_rate(modalities: tuple[str, ...], episodes: int) -> dict:
    from lerobot_hemidiff.cli.demos import parse_args, run

    with tempfile.TemporaryDirectory() as tmp:
        args = parse_args(
            [
                "--task",
                "LiftTray-v0",
                "--episodes",
                str(episodes),
                "--root",
                f"{tmp}/ds",
                "--modalities",
                *modalities,
            ]
        )
        summary = run(args)
    return {
        "demo_episodes_per_min": summary["episodes_per_minute"],
        "demo_seconds": summary["seconds"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=40)
    parser.add_argument("--demo-episodes", type=int, default=3)
    args = parser.parse_args()
    machine = (
        f"{platform.machine()}, {os.cpu_count()} CPU cores (shared), no GPU; load avg {os.getloadavg()[0]:.1f} at start"
    )
    rows = []
    for name, modalities in CONFIGS.items():
        row = {
            "config": name,
            "modalities": list(modalities),
            **step_cost(modalities, args.steps),
        }
        row.update(demo_rate(modalities, args.demo_episodes))
        rows.append(row)
        print(json.dumps(row), flush=True)
    machine += f", {os.getloadavg()[0]:.1f} at the end"
    command = f"MUJOCO_GL=egl .venv/bin/python benchmarks/env_speed.py --steps {args.steps} --demo-episodes {args.demo_episodes}"
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "env_speed.json").write_text(
        json.dumps({"command": command, "machine": machine, "results": rows}, indent=1)
    )
    lines = [
        "# gym_bimanual env speed (LiftTray-v0, 10 Hz control, 3 cameras at 96x128, 512 points)",
        "",
        f"Command: `{command}`; machine: {machine}.",
        "Target: <= 50 ms per control step with all modalities.",
        "",
        (
            "| config | wall ms / step (mean) | wall ms / step (median) | CPU ms / step (median) "
            "| observe wall ms (median) | steps / s (wall) | demo episodes / min |"
        ),
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['config']} | {r['step_ms_mean']} | {r['step_ms_median']} | {r['step_cpu_ms_median']} | "
            f"{r['observe_ms_median']} | "
            f"{r['steps_per_s']} | {r['demo_episodes_per_min']} |"
        )
    (RESULTS / "env_speed.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
