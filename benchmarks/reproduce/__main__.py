"""Paper-claims benchmark (HemiDiff Tables II-IV, Fig. 9/11 analogs) on gym_bimanual, through the public CLIs.

    .venv/bin/python -m benchmarks.reproduce --protocol cpu --budget        # project the wall time first
    .venv/bin/python -m benchmarks.reproduce --protocol cpu --calibrate     # choose difficulty/demos/steps per task
    .venv/bin/python -m benchmarks.reproduce --protocol cpu [--tasks LiftTray-v0] [--methods diffusion hemidiff]
    .venv/bin/python -m benchmarks.reproduce --protocol cpu --report-only  # rebuild the reports from the files
    .venv/bin/python -m benchmarks.reproduce --micro --workdir /tmp/w --results /tmp/r   # test-sized run

Every (method, task) cell trains with `lerobot-train --policy.type=...` on the same `hemidiff-demos` dataset and is
evaluated with `lerobot-eval --env.type=bimanual` on fixed seeds; robustness cells are eval-only reruns of the same
checkpoint with `--env.perturbations=...`. Resumable: a cell in ledger.json is never redone, a crashed training run
resumes from its last checkpoint, and a cell whose CLI run fails is listed at the end while the others go on.
Writes, under benchmarks/results/reproduce/<protocol>/ after every cell (commit that folder yourself): ledger.json
(every cell), claims.md (the full report, generated from it), PNG plots, and the shared-schema results.json /
report.md (benchmarks.reproduce.summary).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import sys
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from .. import provenance
from . import budget, cells, heterogeneous, summary
from .diagnostics import rollout_diagnostics
from .methods import METHODS, trained_by

STAGES = ("main", "robustness", "heterogeneous", "diagnostics")
"""The runner's tables, in the order their cells are queued."""
CALIBRATION_METHODS = ["diffusion_blind", "diffusion"]
"""The calibration's pair: a blind policy that must fail, a camera policy that must land in the target range."""
from .plots import write_plots
from .report import calibration_markdown, markdown

HERE = Path(__file__).parent
BENCHMARKS = HERE.parent
PROTOCOLS = BENCHMARKS / "protocols"


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--protocol", default="small", help="small, full, micro, or a protocol JSON path")
    parser.add_argument("--micro", action="store_true", help="the test-sized protocol (same as --protocol micro)")
    parser.add_argument("--tasks", nargs="+", help="subset of the protocol's tasks")
    parser.add_argument("--methods", nargs="+", choices=list(METHODS), help="subset of the protocol's methods")
    parser.add_argument("--calibrate", action="store_true", help="run the diffusion calibration grid and exit")
    parser.add_argument("--stages", nargs="+", choices=STAGES, default=list(STAGES),
                        help="which tables to run (default: all); the others keep what the ledger has")
    parser.add_argument(
        "--report-only", action="store_true", help="rebuild every report and plot from the results files, run nothing"
    )
    parser.add_argument(
        "--jobs", type=int, default=1, help="trainings and evaluations run at once (a GPU protocol: several on one card)"
    )
    parser.add_argument(
        "--budget", action="store_true", help="measure this machine's rates, project the protocol's wall time, exit"
    )
    parser.add_argument("--workdir", type=Path, help="datasets, checkpoints, logs (default runs/reproduce/<protocol>)")
    parser.add_argument("--results", type=Path, help="results folder (default benchmarks/results/reproduce/<protocol>)")
    args = parser.parse_args(argv)
    if args.micro:
        args.protocol = "micro"
    return args


def load_json(path: Path, default: dict) -> dict:
    return json.loads(path.read_text()) if path.exists() else default


def setting_key(setting: dict) -> str:
    """The name of a training setting (difficulty, demos, steps) in results and folder names."""
    return f"{setting['difficulty']}_{setting['demos']}demos_{setting['steps']}steps"


def calibrate(work: Path, protocol: dict, name: str, tasks: list[str], out: Path, invocation: provenance.Run) -> None:
    """Per task, try the calibration grid in order until a setting is one where perception matters: the blind
    baseline (LeRobot diffusion on the state only) at most `blind_max` and LeRobot diffusion with RGB within
    `target`. Every run is saved as it finishes."""
    c = protocol["calibration"]
    path = out / "calibration.json"
    cal = load_json(path, {"protocol": name, "runs": {}, "chosen": {}})
    cal.update(
        target=c["target"], blind_max=c["blind_max"], methods=CALIBRATION_METHODS,
        difficulties=protocol.get("difficulties", {}),
    )
    low, high = c["target"]
    batch = json.loads(cells.config_path(protocol, "diffusion").read_text())["batch_size"]

    def save(message: str) -> None:
        cal["provenance"] = invocation.finish()
        path.write_text(json.dumps(cal, indent=2))
        (out / "calibration.md").write_text(calibration_markdown(cal))
        summary.write(out, name, summary.calibration_section(cal))
        print(f"reproduce: calibration {message}", flush=True)

    def in_target(run: dict) -> bool:
        blind, rgb = (run[m]["success_rate"] for m in CALIBRATION_METHODS)
        return blind <= c["blind_max"] and low <= rgb <= high

    save("started")
    for task in tasks:
        runs = cal["runs"].setdefault(task, {})
        for setting in c["grid"]:
            key = setting_key(setting)
            run = runs.setdefault(key, {"setting": setting, "batch_size": batch})
            if run["batch_size"] != batch:
                raise ValueError(f"calibration run {task} {key} was trained at batch {run['batch_size']}, the "
                                 f"protocol's diffusion config now says {batch}: move that run out of {path} first")
            for method in CALIBRATION_METHODS:
                if method not in run:
                    checkpoint, seconds = cells.train(work, protocol, method, task, setting)
                    result = cells.evaluate(
                        work, protocol, method, task, checkpoint, setting["difficulty"], c["eval_episodes"]
                    )
                    run[method] = {**result, "train_seconds": seconds, "git_commit": invocation.commit}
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


def machine(protocol: dict) -> str:
    return f"{platform.node()} ({platform.machine()}, {os.cpu_count()} CPUs, device {protocol['train']['device']})"


def project_budget(
    work: Path, protocol: dict, name: str, tasks: list[str], methods: list[str], out: Path, run: provenance.Run,
    jobs: int,
) -> None:
    """Probe the rates of every policy the protocol trains on each task (runs under `work`, removed afterwards),
    then write budget.json and budget.md with the projected wall time, serial and spread over `jobs` workers."""
    before = budget.load()
    trained = list(dict.fromkeys([*CALIBRATION_METHODS, *(trained_by(m) for m in methods)]))
    rates = {task: budget.probe(work, protocol, task, trained) for task in tasks}
    result = {
        "protocol": name,
        "machine": machine(protocol),
        "load": [before, budget.load()],
        "jobs": jobs,
        "threads": int(os.environ.get("OMP_NUM_THREADS", os.cpu_count() or 1)),
        "rates": rates,
        "rows": budget.project(protocol, rates, methods, CALIBRATION_METHODS),
        "provenance": run.finish(),
    }
    (out / "budget.json").write_text(json.dumps(result, indent=2))
    (out / "budget.md").write_text(budget.markdown(result))
    summary.write(out, name, summary.budget_section(result))
    shutil.rmtree(work, ignore_errors=True)
    print(budget.markdown(result))


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    args, run = parse_args(argv), provenance.start("reproduce", argv)
    os.environ.setdefault("MUJOCO_GL", "egl")
    if args.jobs > 1:  # runs at once share the cores; more threads than cores each slows every one of them
        os.environ.setdefault("OMP_NUM_THREADS", str(max(1, (os.cpu_count() or 1) // args.jobs)))
    protocol_path = PROTOCOLS / f"{args.protocol}.json" if "/" not in args.protocol else Path(args.protocol)
    protocol, name = json.loads(protocol_path.read_text()), protocol_path.stem
    tasks = [t for t in protocol["tasks"] if not args.tasks or t in args.tasks]
    methods = [m for m in protocol["methods"] if not args.methods or m in args.methods]
    work = (args.workdir or Path("runs/reproduce") / name).resolve()
    out = args.results or BENCHMARKS / "results" / "reproduce" / name
    out.mkdir(parents=True, exist_ok=True)
    if args.report_only:
        if (out / "calibration.json").exists():
            (out / "calibration.md").write_text(calibration_markdown(json.loads((out / "calibration.json").read_text())))
        if (out / "ledger.json").exists():
            ledger = json.loads((out / "ledger.json").read_text())
            (out / "claims.md").write_text(markdown(ledger))
            write_plots(ledger, out)
        return summary.rebuild(out, name)
    if args.calibrate:
        return calibrate(work, protocol, name, tasks, out, run)
    if args.budget:
        return project_budget(work / "budget", protocol, name, tasks, methods, out, run, args.jobs)

    chosen = load_json(out / "calibration.json", {"chosen": {}})["chosen"]
    path = out / "ledger.json"
    results = load_json(path, {"cells": {}, "robustness": {}, "diagnostics": {}})
    results.update(
        protocol=name,
        protocol_settings=protocol,
        machine=machine(protocol),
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

    lock = threading.Lock()

    def save(message: str) -> None:
        with lock:
            results["provenance"] = run.finish()
            path.write_text(json.dumps(results, indent=2))
            (out / "claims.md").write_text(markdown(results))
            summary.write(out, name, summary.success_section(results))
            write_plots(results, out)
            print(f"reproduce: {message}", flush=True)

    def setting_of(task: str) -> dict:
        return {k: v for k, v in settings[task].items() if k != "source"}

    pending = []  # (table, keys, task, fn, needs) of every cell not yet done under its task's setting; `needs`:
    # ("train", method, task) or ("heterogeneous",), what must be trained before its evaluation

    table_order: dict[int, list[str]] = {}  # id(table) -> its cells' keys in table order (cells finish in any order)

    def cell(table: dict, keys: list[str], task: str, fn, needs: tuple) -> None:
        *parents, last = keys
        for k in parents:
            table = table.setdefault(k, {})
        table_order.setdefault(id(table), []).append(last)
        if table.get(last, {}).get("setting") == setting_of(task):
            print(f"reproduce: {' / '.join(keys)} done, skipped", flush=True)
        else:
            pending.append((table, keys, task, fn, needs))

    train_seconds: dict[tuple[str, str], float | None] = {}

    def train(method: str, task: str) -> Path:
        checkpoint, seconds = cells.train(work, protocol, method, task, setting_of(task))
        if seconds is not None:
            train_seconds[(trained_by(method), task)] = seconds
        return checkpoint

    def nominal(method: str, task: str) -> dict:
        checkpoint = train(method, task)
        result = cells.evaluate(
            work, protocol, method, task, checkpoint, settings[task]["difficulty"], protocol["eval"]["episodes"]
        )
        seconds = train_seconds.get((trained_by(method), task)) if method == trained_by(method) else None
        return {**result, "train_seconds": seconds, "checkpoint": str(checkpoint.relative_to(work))}

    for method in methods if "main" in args.stages else []:
        for task in tasks:
            cell(results["cells"], [method, task], task, lambda m=method, t=task: nominal(m, t),
                 ("train", trained_by(method), task))

    rob = protocol["robustness"]
    for method in (m for m in rob["methods"] if m in methods and "robustness" in args.stages):
        for task in (t for t in rob["tasks"] if t in tasks):
            for pert in rob["perturbations"]:

                def perturbed(m=method, t=task, x=pert):
                    return cells.evaluate(
                        work, protocol, m, t, train(m, t), settings[t]["difficulty"], protocol["eval"]["episodes"], x
                    )

                cell(results["robustness"], [method, task, pert], task, perturbed, ("train", trained_by(method), task))

    hetero = protocol.get("heterogeneous")
    hetero = hetero if hetero and hetero["task"] in tasks and "hemidiff" in methods and "heterogeneous" in args.stages else None
    if hetero:
        for row in heterogeneous.ROWS:
            cell(
                results.setdefault("heterogeneous", {}), [hetero["task"], row], hetero["task"],
                lambda r=row: heterogeneous.evaluate_row(work, protocol, hetero["task"], setting_of(hetero["task"]), r),
                ("heterogeneous",),
            )
        for row in heterogeneous.ROUTED:
            cell(
                results.setdefault("heterogeneous_router", {}), [hetero["task"], row], hetero["task"],
                lambda r=row: heterogeneous.router_weights(work, protocol, hetero["task"], setting_of(hetero["task"]), r),
                ("heterogeneous",),
            )

    if "hemidiff" in methods and "diagnostics" in args.stages:
        diag = protocol["diagnostics"]
        for task in tasks:
            cases = [None] + ([diag["perturbation"]] if diag.get("perturbation") and task == diag["router_plot_task"] else [])
            for pert in cases:

                def diagnose(t=task, x=pert):
                    checkpoint = train("hemidiff", t)
                    return rollout_diagnostics(checkpoint, protocol, t, settings[t]["difficulty"], diag["seed"], x)

                cell(results["diagnostics"], [task, pert or "nominal"], task, diagnose, ("train", "hemidiff", task))

    failed: list[str] = []  # cells whose run raised; the others go on

    def complete(table: dict, keys: list[str], task: str, fn, needs: tuple, ready=None) -> None:
        """Run one cell (after `ready`, the future of what it needs, when given) and save it."""
        try:
            if ready is not None:
                ready.result()
            value = {**fn(), "setting": setting_of(task)}
        except RuntimeError as err:  # a CLI run failed (`cells.run`; the message names its log)
            with lock:
                failed.append(f"{' / '.join(keys)}: {str(err).splitlines()[0]}")
            print(f"reproduce: {' / '.join(keys)} FAILED: {err}", flush=True)
            return
        with lock:
            table[keys[-1]] = value
            rank = table_order[id(table)]
            for k in sorted(table, key=lambda k: rank.index(k) if k in rank else len(rank)):
                table[k] = table.pop(k)
        save(" / ".join(keys))

    if args.jobs > 1 and pending:
        # Trainings first, `jobs` at a time (each task's demos once, before its trainings), then every cell, those
        # whose checkpoints exist already first; a cell whose training is still running waits for it.
        needed = list(dict.fromkeys(c[4] for c in pending))
        with ThreadPoolExecutor(args.jobs) as pool:
            list(pool.map(lambda t: cells.demos(work, protocol, t, settings[t]["difficulty"], settings[t]["demos"]), tasks))
            trained = {n: n[0] == "train" and cells.trained(work, n[1], n[2], setting_of(n[2])) for n in needed}
            ready = {
                n: pool.submit(train, n[1], n[2]) if n[0] == "train" else
                pool.submit(heterogeneous.checkpoints, work, protocol, hetero["task"], setting_of(hetero["task"]), args.jobs)
                for n in sorted(needed, key=lambda n: trained[n])  # trainings to run first
            }
            queue = sorted(pending, key=lambda c: not trained[c[4]])
            for job in [pool.submit(complete, *c, ready[c[4]]) for c in queue]:
                job.result()
    else:
        for c in pending:
            complete(*c)
    save("report regenerated")
    if failed:
        sys.exit("reproduce: these cells failed (rerun the same command to retry them):\n  " + "\n  ".join(failed))


if __name__ == "__main__":
    main()
