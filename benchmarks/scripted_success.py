"""Success rate of the scripted experts on every gym_bimanual task, state-only (no rendering).

Run from the repository root:

    .venv/bin/python -m benchmarks.scripted_success --seeds 50
    .venv/bin/python -m benchmarks.scripted_success --seeds 2 --tasks LiftTray --difficulties easy --results /tmp/s

Writes ``benchmarks/results/scripted_success/`` (``results.json``, ``report.md``). Episode ``i`` uses
``env.reset(seed=i)`` and expert rng ``numpy.random.default_rng(i)``; success is the env's ``info["is_success"]`` at
the episode end.
"""

from __future__ import annotations

import argparse
import json
import time

import gym_bimanual
import gymnasium as gym
import numpy as np
from gym_bimanual.scripted import make_expert, rollout

from benchmarks import schema

SUITE = "scripted_success"
TITLE = "Scripted expert success (gym_bimanual, state-only)"
COLUMNS = [
    schema.column("task"), schema.column("difficulty"),
    schema.column("successes", fmt="{successes}/{episodes}"), schema.column("success_rate", "rate", "{success_rate:.2f}"),
    schema.column("mean_steps", "mean steps", "{mean_steps:.1f}"),
    schema.column("seconds_per_episode", "s / episode", "{seconds_per_episode:.2f}"),
    schema.column("failed_seeds", "failed seeds"),
]
SETTINGS = {"control_hz": 10, "observation": "state only"}


def measure(task: str, difficulty: str, seeds: int) -> dict:
    env = gym.make(f"gym_bimanual/{task}-v0", modalities=(), difficulty=difficulty)
    outcomes, start = [], time.perf_counter()
    for seed in range(seeds):
        expert = make_expert(env, np.random.default_rng(seed))
        outcomes.append(rollout(env, expert, seed))
    elapsed = time.perf_counter() - start
    env.close()
    successes = sum(o.success for o in outcomes)
    return {
        "task": task,
        "difficulty": difficulty,
        "episodes": seeds,
        "successes": successes,
        "success_rate": successes / seeds,
        "mean_steps": float(np.mean([o.steps for o in outcomes])),
        "failed_seeds": [i for i, o in enumerate(outcomes) if not o.success],
        "seconds_per_episode": elapsed / seeds,
    }


def section(rows: list[dict], prov: dict, settings: dict) -> dict:
    return schema.section("success", "Scripted expert success per task and difficulty", COLUMNS, rows,
                          provenance=prov, settings=settings)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=50, help="episodes per task and difficulty")
    parser.add_argument("--tasks", nargs="+", default=list(gym_bimanual.TASKS), help="task names")
    parser.add_argument("--difficulties", nargs="+", default=["easy", "medium", "hard"], help="difficulty presets")
    args, run = schema.start(parser, SUITE, argv)
    rows = []
    for task in args.tasks:
        for difficulty in args.difficulties:
            rows.append(measure(task, difficulty, args.seeds))
            print(json.dumps(rows[-1]), flush=True)
    schema.merge(args.results, SUITE, TITLE, section(rows, run.finish(), SETTINGS))


if __name__ == "__main__":
    main()
