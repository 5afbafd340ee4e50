"""Paper-claims benchmark (HemiDiff Tables II-IV, Fig. 9/11 analogs) on gym_bimanual, through the public CLIs.

    .venv/bin/python benchmarks/reproduce.py --protocol small [--tasks PegInHole-v0] [--methods diffusion hemidiff]
    .venv/bin/python benchmarks/reproduce.py --protocol small --calibrate     # choose demos/steps/difficulty first
    .venv/bin/python benchmarks/reproduce.py --micro --workdir /tmp/w --results /tmp/r   # test-sized run

Every (method, task) cell trains with `lerobot-train --policy.type=...` on the same `hemidiff-demos` dataset and is
evaluated with `lerobot-eval --env.type=bimanual` on fixed seeds; robustness cells are eval-only reruns of the same
checkpoint with `--env.perturbations=...`. Resumable: a cell in results.json is never redone, a crashed training run
resumes from its last checkpoint. Writes results.json, report.md (generated from the JSON) and PNG plots under
benchmarks/results/reproduce/<protocol>/; `--commit` commits that folder after every cell.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import time
from pathlib import Path

from reproduce import cells
from reproduce.diagnostics import rollout_diagnostics
from reproduce.methods import METHODS

CALIBRATION_METHODS = ["diffusion_blind", "diffusion"]
"""The calibration's pair: a blind policy that must fail, a camera policy that must land in the target range."""
from reproduce.plots import write_plots
from reproduce.report import calibration_markdown, markdown

HERE = Path(__file__).parent
PROTOCOLS = HERE / "protocols"


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--protocol", default="small", help="small, full, micro, or a protocol JSON path")
    parser.add_argument("--micro", action="store_true", help="the test-sized protocol (same as --protocol micro)")
    parser.add_argument("--tasks", nargs="+", help="subset of the protocol's tasks")
    parser.add_argument("--methods", nargs="+", choices=list(METHODS), help="subset of the protocol's methods")
    parser.add_argument("--calibrate", action="store_true", help="run the diffusion calibration grid and exit")
    parser.add_argument("--workdir", type=Path, help="datasets, checkpoints, logs (default runs/reproduce/<protocol>)")
    parser.add_argument("--results", type=Path, help="results folder (default benchmarks/results/reproduce/<protocol>)")
    parser.add_argument("--commit", action="store_true", help="git-commit the results folder after every cell")
    args = parser.parse_args(argv)
    if args.micro:
        args.protocol = "micro"
    return args


def load_json(path: Path, default: dict) -> dict:
    return json.loads(path.read_text()) if path.exists() else default


def commit(folder: Path, message: str) -> None:
    """Commit only `folder` (retrying while another process holds the index lock)."""
    for _ in range(10):
        add = subprocess.run(["git", "add", str(folder)], check=False, capture_output=True, text=True)
        done = add.returncode == 0 and subprocess.run(
            ["git", "commit", "-q", "-m", message, "--", str(folder)], check=False, capture_output=True, text=True
        ).returncode in (0, 1)
        if done and "index.lock" not in add.stderr:
            return
        time.sleep(3)
    print(f"reproduce: could not commit {folder}: {add.stderr.strip()}")


def setting_key(setting: dict) -> str:
    """The name of a training setting (difficulty, demos, steps) in results and folder names."""
    return f"{setting['difficulty']}_{setting['demos']}demos_{setting['steps']}steps"


def calibrate(work: Path, protocol: dict, name: str, tasks: list[str], out: Path, git: bool) -> None:
    """Per task, try the calibration grid in order until a setting is one where perception matters: the blind
    baseline (LeRobot diffusion on the state only) at most `blind_max` and LeRobot diffusion with RGB within
    `target`. Every run is saved (and committed with `git`) as it finishes."""
    c = protocol["calibration"]
    path = out / "calibration.json"
    cal = load_json(path, {"protocol": name, "runs": {}, "chosen": {}})
    cal.update(
        target=c["target"], blind_max=c["blind_max"], methods=CALIBRATION_METHODS,
        difficulties=protocol.get("difficulties", {}),
    )
    low, high = c["target"]

    def save(message: str) -> None:
        path.write_text(json.dumps(cal, indent=2))
        (out / "calibration.md").write_text(calibration_markdown(cal))
        print(f"reproduce: calibration {message}", flush=True)
        if git:
            commit(out, f"reproduce {name}: calibration {message}")

    def in_target(run: dict) -> bool:
        blind, rgb = (run[m]["success_rate"] for m in CALIBRATION_METHODS)
        return blind <= c["blind_max"] and low <= rgb <= high

    for task in tasks:
        runs = cal["runs"].setdefault(task, {})
        for setting in c["grid"]:
            key = setting_key(setting)
            run = runs.setdefault(key, {"setting": setting})
            for method in CALIBRATION_METHODS:
                if method not in run:
                    checkpoint, seconds = cells.train(work, protocol, method, task, setting)
                    result = cells.evaluate(
                        work, protocol, method, task, checkpoint, setting["difficulty"], c["eval_episodes"]
                    )
                    run[method] = {**result, "train_seconds": seconds}
                    save(f"{task} {key} {method}")
            if in_target(run):
                cal["chosen"][task] = {"key": key, **setting, "in_target": True}
                break
        else:
            middle = (low + high) / 2
            key = min(
                runs,
                key=lambda k: (runs[k]["diffusion_blind"]["success_rate"] > c["blind_max"],
                               abs(runs[k]["diffusion"]["success_rate"] - middle)),
            )
            cal["chosen"][task] = {"key": key, **runs[key]["setting"], "in_target": False}
        save(f"{task} chosen {cal['chosen'][task]['key']}")
    print(calibration_markdown(cal))


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    os.environ.setdefault("MUJOCO_GL", "egl")
    protocol_path = PROTOCOLS / f"{args.protocol}.json" if "/" not in args.protocol else Path(args.protocol)
    protocol, name = json.loads(protocol_path.read_text()), protocol_path.stem
    tasks = [t for t in protocol["tasks"] if not args.tasks or t in args.tasks]
    methods = [m for m in protocol["methods"] if not args.methods or m in args.methods]
    work = (args.workdir or Path("runs/reproduce") / name).resolve()
    out = args.results or HERE / "results" / "reproduce" / name
    out.mkdir(parents=True, exist_ok=True)
    if args.calibrate:
        return calibrate(work, protocol, name, tasks, out, args.commit)

    chosen = load_json(out / "calibration.json", {"chosen": {}})["chosen"]
    path = out / "results.json"
    results = load_json(path, {"cells": {}, "robustness": {}, "diagnostics": {}})
    results.update(
        protocol=name,
        protocol_settings=protocol,
        machine=f"{platform.node()} ({platform.machine()}, "
        f"{os.cpu_count()} CPUs, device {protocol['train']['device']})",
        tasks=sorted(set(results.get("tasks", [])) | set(tasks), key=protocol["tasks"].index),
        methods=sorted(set(results.get("methods", [])) | set(methods), key=protocol["methods"].index),
    )
    settings = results.setdefault("settings", {})
    for task in tasks:
        if task in chosen:
            settings[task] = {k: chosen[task][k] for k in ("difficulty", "demos", "steps")} | {"source": "calibration"}
        else:
            settings[task] = {
                "difficulty": protocol["difficulty"],
                "demos": protocol["demos"],
                "steps": protocol["steps"],
                "source": "protocol default",
            }

    def save(message: str) -> None:
        path.write_text(json.dumps(results, indent=2))
        (out / "report.md").write_text(markdown(results))
        write_plots(results, out)
        print(f"reproduce: {message}", flush=True)
        if args.commit:
            commit(out, f"reproduce {name}: {message}")

    def cell(table: dict, keys: list[str], task: str, fn) -> None:
        """Run `fn` for a missing cell (or one recorded under other training settings of `task`); save at once."""
        *parents, last = keys
        for k in parents:
            table = table.setdefault(k, {})
        setting = {k: v for k, v in settings[task].items() if k != "source"}
        if table.get(last, {}).get("setting") == setting:
            print(f"reproduce: {' / '.join(keys)} done, skipped", flush=True)
            return
        table[last] = {**fn(setting), "setting": setting}
        save(" / ".join(keys))

    def nominal(method: str, task: str, setting: dict) -> dict:
        checkpoint, seconds = cells.train(work, protocol, method, task, setting)
        result = cells.evaluate(
            work, protocol, method, task, checkpoint, setting["difficulty"], protocol["eval"]["episodes"]
        )
        return {**result, "train_seconds": seconds, "checkpoint": str(checkpoint.relative_to(work))}

    for method in methods:
        for task in tasks:
            cell(results["cells"], [method, task], task, lambda s, m=method, t=task: nominal(m, t, s))

    rob = protocol["robustness"]
    for method in (m for m in rob["methods"] if m in methods):
        for task in (t for t in rob["tasks"] if t in tasks):
            for pert in rob["perturbations"]:

                def perturbed(s, m=method, t=task, x=pert):
                    checkpoint, _ = cells.train(work, protocol, m, t, s)
                    return cells.evaluate(
                        work, protocol, m, t, checkpoint, s["difficulty"], protocol["eval"]["episodes"], x
                    )

                cell(results["robustness"], [method, task, pert], task, perturbed)

    if "hemidiff" in methods:
        for task in tasks:

            def diagnose(s, t=task):
                checkpoint, _ = cells.train(work, protocol, "hemidiff", t, s)
                return rollout_diagnostics(checkpoint, protocol, t, s["difficulty"], protocol["diagnostics"]["seed"])

            cell(results["diagnostics"], [task], task, diagnose)
    save("report regenerated")


if __name__ == "__main__":
    main()
