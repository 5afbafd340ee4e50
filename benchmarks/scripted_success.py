"""Success rate of the scripted experts on every gym_bimanual task, state-only (no rendering).

Run from the repository root:

    .venv/bin/python benchmarks/scripted_success.py --seeds 50

Writes ``benchmarks/results/scripted_success.json`` and ``.md``. Episode ``i`` uses ``env.reset(seed=i)`` and
expert rng ``numpy.random.default_rng(i)``; success is the env's ``info["is_success"]`` at the episode end.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import gym_bimanual
import gymnasium as gym
import numpy as np
from gym_bimanual.scripted import make_expert, rollout

RESULTS = Path(__file__).parent / "results"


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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=50, help="episodes per task and difficulty")
    parser.add_argument("--tasks", nargs="+", default=list(gym_bimanual.TASKS), help="task names")
    parser.add_argument("--difficulties", nargs="+", default=["easy", "medium", "hard"], help="difficulty presets")
    parser.add_argument("--out", type=Path, default=RESULTS / "scripted_success", help="output path without suffix")
    args = parser.parse_args()
    rows = []
    for task in args.tasks:
        for difficulty in args.difficulties:
            row = measure(task, difficulty, args.seeds)
            print(json.dumps(row))
            rows.append(row)
    meta = {
        "command": " ".join(["python", "benchmarks/scripted_success.py", *sys.argv[1:]]),
        "machine": f"{platform.machine()}, {os.cpu_count()} CPU cores (shared), no GPU",
        "control_hz": 10,
        "observation": "state only",
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".json").write_text(json.dumps({"meta": meta, "results": rows}, indent=2) + "\n")
    lines = [
        "# Scripted expert success (gym_bimanual, state-only)",
        "",
        f"Command: `{meta['command']}`; machine: {meta['machine']}.",
        "",
        "| task | difficulty | successes | rate | mean steps | s / episode | failed seeds |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['task']} | {r['difficulty']} | {r['successes']}/{r['episodes']} | {r['success_rate']:.2f} | "
            f"{r['mean_steps']:.1f} | {r['seconds_per_episode']:.2f} | {r['failed_seeds']} |"
        )
    args.out.with_suffix(".md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
