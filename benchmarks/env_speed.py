"""Control-step cost of the gym_bimanual envs per sensor configuration, and demo recording throughput.

Run from the repository root:

    MUJOCO_GL=egl .venv/bin/python -m benchmarks.env_speed --steps 40 --demo-episodes 3
    MUJOCO_GL=egl .venv/bin/python -m benchmarks.env_speed --steps 3 --demo-episodes 1 --only state --results /tmp/e

For each configuration, the LiftTray scripted expert drives the env for ``--steps`` control steps (10 Hz, 50
physics steps each); the time per ``env.step`` is split into the observation (``SensorSuite.observe``) and the
rest (physics, control ramp, task evaluation). Wall time and this process's CPU time (all its threads, the
software renderer's included) are both reported: on a shared machine the wall time grows with the load of other
processes, the CPU time much less. Then ``hemidiff-demos`` records ``--demo-episodes`` episodes per
configuration into a temporary dataset: episodes per minute (expert + env + writing the LeRobot dataset). The
machine's fp32 matmul rate, measured first, goes into the settings as the run's speed reference. Writes
``benchmarks/results/env_speed/`` (``results.json``, ``report.md``).
"""

from __future__ import annotations

import argparse
import json
import re
import tempfile
import time

import gym_bimanual  # noqa: F401
import gymnasium as gym
import numpy as np
from gym_bimanual.scripted import make_expert

from benchmarks import schema
from benchmarks.training_speed import matmul_gflops

SUITE = "env_speed"
TITLE = "gym_bimanual env speed (LiftTray-v0, 10 Hz control, 3 cameras at 96x128, 512 points)"
COLUMNS = [
    schema.column("config"), schema.column("step_ms_mean", "wall ms / step (mean)"),
    schema.column("step_ms_median", "wall ms / step (median)"),
    schema.column("step_cpu_ms_median", "CPU ms / step (median)"),
    schema.column("observe_ms_median", "observe wall ms (median)"), schema.column("steps_per_s", "steps / s (wall)"),
    schema.column("demo_episodes_per_min", "demo episodes / min"),
]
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
    from lerobot_hemidiff.workflows.demos import DemosConfig, run

    with tempfile.TemporaryDirectory() as tmp:
        summary = run(DemosConfig(task="LiftTray-v0", episodes=episodes, root=f"{tmp}/ds", modalities=list(modalities)))
    return {
        "demo_episodes_per_min": summary["episodes_per_minute"],
        "demo_seconds": summary["seconds"],
    }


def section(rows: list[dict], prov: dict, settings: dict) -> dict:
    return schema.section("steps", "Control-step cost and demo recording rate per sensor configuration", COLUMNS, rows,
                          provenance=prov, settings=settings,
                          notes=["Target: <= 50 ms per control step with all modalities."])


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=40, help="timed control steps per configuration")
    parser.add_argument("--demo-episodes", type=int, default=3, help="hemidiff-demos episodes per configuration")
    parser.add_argument("--only", default="", help="regex: measure only the configurations whose name matches")
    args, run = schema.start(parser, SUITE, argv)
    gflops = matmul_gflops()  # the day's speed reference, measured before the configurations
    rows = []
    for name, modalities in CONFIGS.items():
        if not re.search(args.only, name):
            continue
        row = {"config": name, "modalities": list(modalities), **step_cost(modalities, args.steps)}
        row.update(demo_rate(modalities, args.demo_episodes))
        rows.append(row)
        print(json.dumps(row), flush=True)
    settings = {"steps": args.steps, "demo_episodes": args.demo_episodes, "matmul_gflops": round(gflops, 1)}
    schema.merge(args.results, SUITE, TITLE, section(rows, run.finish(), settings))


if __name__ == "__main__":
    main()
