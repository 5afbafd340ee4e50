"""Success rate of the scripted experts on LeRobot's ALOHA simulation (gym-aloha), without rendering, and the cost of
an env step with and without gym-aloha's renders.

Run from the repository root:

    .venv/bin/python -m benchmarks.aloha_scripted --seeds 50
    .venv/bin/python -m benchmarks.aloha_scripted --seeds 2 --tasks AlohaInsertion-v0 --results /tmp/s

Writes ``benchmarks/results/aloha_scripted/`` (``results.json``, ``report.md``). Episode ``i`` uses
``env.reset(seed=i)`` (gym-aloha's ``sample_box_pose`` / ``sample_insertion_pose``, as in lerobot-eval) and expert rng
``numpy.random.default_rng(i)``; success is gym-aloha's reward 4 (``info["is_success"]``) at any step of the 400-step
episode, as lerobot-eval counts it. The step cost replays one expert episode's first ``--steps`` actions through the
env as lerobot-eval builds it (three 480x640 renders a step), through the same env without rendering, and without
rendering plus the one top-camera render the demonstration recorder draws.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from benchmarks import schema
from lerobot_hemidiff.aloha import scripted, tasks

SUITE = "aloha_scripted"
TITLE = "Scripted expert success on LeRobot's ALOHA simulation (gym-aloha)"
SUCCESS_COLUMNS = [
    schema.column("task"),
    schema.column("successes", fmt="{successes}/{episodes}"),
    schema.column("success_rate", "rate", "{success_rate:.2f}"),
    schema.column("mean_steps", "mean steps to success", "{mean_steps:.1f}"),
    schema.column("seconds_per_episode", "s / episode", "{seconds_per_episode:.2f}"),
    schema.column("failed_seeds", "failed seeds"),
]
STEP_COLUMNS = [
    schema.column("task"),
    schema.column("mode"),
    schema.column("median_s", "median s / step", "{median_s:.4f}"),
    schema.column("steps"),
]
STEP_MODES = ("gym-aloha step (3 renders of 480x640)", "step without rendering",
              "step without rendering + top camera 480x640")


def measure_success(task: str, seeds: int) -> dict:
    env = tasks.make_env(task)
    outcomes, start = [], time.perf_counter()
    for seed in range(seeds):
        outcomes.append(scripted.rollout(env, scripted.make_expert(task, env, np.random.default_rng(seed)), seed))
    elapsed = time.perf_counter() - start
    env.close()
    successes = [o for o in outcomes if o.success]
    return {
        "task": task,
        "episodes": seeds,
        "successes": len(successes),
        "success_rate": len(successes) / seeds,
        "mean_steps": float(np.mean([o.steps for o in successes])) if successes else None,
        "failed_seeds": [i for i, o in enumerate(outcomes) if not o.success],
        "max_reward_of_failures": [o.max_reward for o in outcomes if not o.success],
        "seconds_per_episode": elapsed / seeds,
    }


def measure_steps(task: str, steps: int) -> list[dict]:
    """Median seconds of ``env.step`` over the same actions, in each of ``STEP_MODES``."""
    env = tasks.make_env(task)
    expert = scripted.make_expert(task, env, np.random.default_rng(0))
    actions = [s.action for s in scripted.episode(env, expert, 0, max_steps=steps)]

    def timed(top: bool) -> float:
        env.reset(seed=0)
        times = []
        for action in actions:
            start = time.perf_counter()
            env.step(action)
            if top:
                tasks.render_top(env)
            times.append(time.perf_counter() - start)
        return float(np.median(times))

    medians = [timed(top=False)]
    with tasks.without_rendering(env):
        medians += [timed(top=False), timed(top=True)]
    env.close()
    return [{"task": task, "mode": mode, "median_s": m, "steps": len(actions)} for mode, m in zip(STEP_MODES, medians)]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=50, help="episodes per task (seeds 0 .. N-1)")
    parser.add_argument("--tasks", nargs="+", default=list(tasks.TASKS), help="gym-aloha task ids")
    parser.add_argument("--steps", type=int, default=20, help="env steps timed per mode")
    args, run = schema.start(parser, SUITE, argv)
    success_rows, step_rows = [], []
    for task in args.tasks:
        success_rows.append(measure_success(task, args.seeds))
        print(json.dumps(success_rows[-1]), flush=True)
        step_rows += measure_steps(task, args.steps)
        print(json.dumps(step_rows[-len(STEP_MODES):]), flush=True)
    prov = run.finish()
    settings = {"episode_length": tasks.EPISODE_LENGTH, "fps": tasks.FPS, "observation": "none (rendering skipped)"}
    sections = [
        schema.section("success", "Scripted expert success per task", SUCCESS_COLUMNS, success_rows,
                       provenance=prov, settings=settings),
        schema.section("step_cost", "Seconds per env step with and without gym-aloha's renders", STEP_COLUMNS,
                       step_rows, provenance=prov, settings={"steps": args.steps, "seed": 0}),
    ]
    schema.merge(args.results, SUITE, TITLE, *sections)


if __name__ == "__main__":
    main()
