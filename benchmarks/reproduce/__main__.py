"""Paper-claims benchmark (HemiDiff Tables II-IV, Fig. 9/11 analogs) on gym_bimanual, through the public CLIs.

    .venv/bin/python -m benchmarks.reproduce --protocol cpu --budget        # project the wall time first
    .venv/bin/python -m benchmarks.reproduce --protocol cpu --calibrate     # choose difficulty/demos/steps per task
    .venv/bin/python -m benchmarks.reproduce --protocol cpu [--tasks LiftTray-v0] [--methods diffusion hemidiff]
    .venv/bin/python -m benchmarks.reproduce --protocol cpu --report-only  # rebuild the reports from the files
    .venv/bin/python -m benchmarks.reproduce --micro --workdir /tmp/w --results /tmp/r   # test-sized run

Every (method, task) cell trains with `lerobot-train --policy.type=...` (a retrained router: `--policy.path=` the
HemiDiff checkpoint) on the same `hemidiff-demos` dataset and is evaluated with `lerobot-eval --env.type=bimanual`
on fixed seeds; robustness cells are eval-only reruns of the same checkpoint with `--env.perturbations=...`. Each
cell records the commit and time of its evaluation and of its checkpoint's training (`records`). Resumable: a cell in ledger.json is never redone, a crashed training run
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
from . import budget, cells, heterogeneous, records, summary
from .diagnostics import rollout_diagnostics
from .methods import METHODS, trained_by
from .plots import write_plots
from .report import ROUTER_TRACES, calibration_markdown, markdown

STAGES = ("main", "robustness", "heterogeneous", "diagnostics")
"""The runner's tables, in the order their cells are queued."""
CALIBRATION_METHODS = ["diffusion_blind", "diffusion"]
"""The calibration's pair: a blind policy that must fail, a camera policy that must land in the target range."""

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
                    run[method] = {**result, "train_seconds": seconds}  # with its `provenance` (records.cell)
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
    before = provenance.load_average()
    trained = budget.probed(protocol, methods, CALIBRATION_METHODS)
    rates = {task: budget.probe(work, protocol, task, trained) for task in tasks}
    result = {
        "protocol": name,
        "machine": machine(protocol),
        "load": [before, provenance.load_average()],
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


def load_protocol(protocol: str) -> tuple[dict, str]:
    """A protocol named under benchmarks/protocols (`cpu`, `micro`, ...) or given as a JSON path, and its name."""
    path = PROTOCOLS / f"{protocol}.json" if "/" not in protocol else Path(protocol)
    return json.loads(path.read_text()), path.stem


def rebuild_reports(out: Path, name: str) -> None:
    """Every report and plot from the results files in `out` (`--report-only`)."""
    if (out / "calibration.json").exists():
        (out / "calibration.md").write_text(calibration_markdown(json.loads((out / "calibration.json").read_text())))
    if (out / "ledger.json").exists():
        ledger = json.loads((out / "ledger.json").read_text())
        (out / "claims.md").write_text(markdown(ledger))
        write_plots(ledger, out)
    summary.rebuild(out, name)


def load_ledger(out: Path, name: str, protocol: dict, tasks: list[str], methods: list[str]) -> dict:
    """The ledger in `out` (or a new one) with this run's tasks and methods added and each task's training setting:
    the calibration's choice, else the protocol's default."""
    chosen = load_json(out / "calibration.json", {"chosen": {}})["chosen"]
    results = load_json(out / "ledger.json", {"cells": {}, "robustness": {}, "diagnostics": {}})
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
    return results


class CellRun:
    """The cells of one run: those not yet done (`pending`), how each is computed, and the ledger every finished cell
    is saved to (with the report, the plots and the shared-schema summary)."""

    def __init__(self, work: Path, protocol: dict, name: str, out: Path, results: dict, invocation: provenance.Run):
        self.work, self.protocol, self.name, self.out = work, protocol, name, out
        self.results, self.invocation = results, invocation
        self.settings = results["settings"]
        self.lock = threading.Lock()
        self.pending: list[tuple] = []  # (table, keys, task, fn, needs) of every cell not yet done under its task's
        # setting; `needs`: ("train", method, task) or ("heterogeneous",), what must be trained before its evaluation
        self.table_order: dict[int, list[str]] = {}  # id(table) -> its cells' keys in table order (any finish order)
        self.train_seconds: dict[tuple[str, str], float | None] = {}
        self.training_locks: dict[tuple[str, str], threading.Lock] = {}  # one run per checkpoint at a time
        self.failed: list[str] = []  # cells whose run raised; the others go on
        self.hetero_task: str | None = None  # the heterogeneous stage's task, when it is queued

    def save(self, message: str) -> None:
        with self.lock:
            self.results["provenance"] = self.invocation.finish()
            (self.out / "ledger.json").write_text(json.dumps(self.results, indent=2))
            (self.out / "claims.md").write_text(markdown(self.results))
            summary.write(self.out, self.name, summary.success_section(self.results))
            write_plots(self.results, self.out)
            print(f"reproduce: {message}", flush=True)

    def setting_of(self, task: str) -> dict:
        return {k: v for k, v in self.settings[task].items() if k != "source"}

    def cell(self, table: dict, keys: list[str], task: str, fn, needs: tuple) -> None:
        """Queue the cell `keys` of `table` unless the ledger has it under the task's setting."""
        *parents, last = keys
        for k in parents:
            table = table.setdefault(k, {})
        self.table_order.setdefault(id(table), []).append(last)
        if table.get(last, {}).get("setting") == self.setting_of(task):
            print(f"reproduce: {' / '.join(keys)} done, skipped", flush=True)
        else:
            self.pending.append((table, keys, task, fn, needs))

    def train(self, method: str, task: str) -> Path:
        """The checkpoint `method` is evaluated on for `task`, trained first if needed (after the checkpoint whose
        router it retrains); a training another worker is running is waited for, not started twice."""
        key = (trained_by(method), task)
        if base := METHODS[key[0]].retrains_router_of:
            self.train(base, task)
        with self.lock:
            lock = self.training_locks.setdefault(key, threading.Lock())
        with lock:
            checkpoint, seconds = cells.train(self.work, self.protocol, method, task, self.setting_of(task))
        if seconds is not None:
            self.train_seconds[key] = seconds
        return checkpoint

    def evaluate(self, method: str, task: str, perturbation: str | None = None) -> dict:
        """`method` on `task` (nominal, or under `perturbation`) from its checkpoint, trained first if needed."""
        return cells.evaluate(self.work, self.protocol, method, task, self.train(method, task),
                              self.settings[task]["difficulty"], self.protocol["eval"]["episodes"], perturbation)

    def nominal(self, method: str, task: str) -> dict:
        checkpoint = self.train(method, task)
        result = cells.evaluate(self.work, self.protocol, method, task, checkpoint, self.settings[task]["difficulty"],
                                self.protocol["eval"]["episodes"])
        seconds = self.train_seconds.get((trained_by(method), task)) if method == trained_by(method) else None
        return {**result, "train_seconds": seconds, "checkpoint": str(checkpoint.relative_to(self.work))}

    def diagnose(self, method: str, task: str, perturbation: str | None) -> dict:
        diag = self.protocol["diagnostics"]
        return rollout_diagnostics(self.train(method, task), self.protocol, task, self.settings[task]["difficulty"],
                                   diag["seed"], perturbation)

    def complete(self, table: dict, keys: list[str], task: str, fn, needs: tuple, ready=None) -> None:
        """Run one cell (after `ready`, the future of what it needs, when given) and save it."""
        try:
            if ready is not None:
                ready.result()
            value = {**fn(), "setting": self.setting_of(task)}
        except RuntimeError as err:  # a CLI run failed (`cells.run`; the message names its log)
            with self.lock:
                self.failed.append(f"{' / '.join(keys)}: {str(err).splitlines()[0]}")
            print(f"reproduce: {' / '.join(keys)} FAILED: {err}", flush=True)
            return
        with self.lock:
            table[keys[-1]] = value
            rank = self.table_order[id(table)]
            for k in sorted(table, key=lambda k: rank.index(k) if k in rank else len(rank)):
                table[k] = table.pop(k)
        self.save(" / ".join(keys))

    def run_pending(self, jobs: int) -> None:
        """Every pending cell, one after another, or with `jobs` workers: trainings first, `jobs` at a time (the
        demos of each task with a pending training once, before its trainings), then every cell, those whose
        checkpoints exist already first; a cell whose training is still running waits for it."""
        if jobs <= 1 or not self.pending:
            for c in self.pending:
                self.complete(*c)
            return
        needed = list(dict.fromkeys(c[4] for c in self.pending))
        training_tasks = list(dict.fromkeys(n[2] for n in needed if n[0] == "train"))
        with ThreadPoolExecutor(jobs) as pool:
            list(pool.map(lambda t: cells.demos(self.work, self.protocol, t, self.settings[t]["difficulty"],
                                                self.settings[t]["demos"]), training_tasks))
            trained = {n: n[0] == "train" and cells.trained(self.work, self.protocol, n[1], n[2],
                                                            self.setting_of(n[2]))
                       for n in needed}
            ready = {
                n: pool.submit(self.train, n[1], n[2]) if n[0] == "train" else
                pool.submit(heterogeneous.checkpoints, self.work, self.protocol, self.hetero_task,
                            self.setting_of(self.hetero_task), jobs)
                for n in sorted(needed, key=lambda n: trained[n])  # trainings to run first
            }
            queue = sorted(self.pending, key=lambda c: not trained[c[4]])
            for job in [pool.submit(self.complete, *c, ready[c[4]]) for c in queue]:
                job.result()


def queue_main(r: CellRun, methods: list[str], tasks: list[str]) -> None:
    """The success table: every method on every task."""
    for method in methods:
        for task in tasks:
            r.cell(r.results["cells"], [method, task], task, lambda m=method, t=task: r.nominal(m, t),
                   ("train", trained_by(method), task))


def queue_robustness(r: CellRun, methods: list[str], tasks: list[str]) -> None:
    """The robustness table: the protocol's methods and tasks under each perturbation, from the nominal checkpoints."""
    rob = r.protocol["robustness"]
    for method in (m for m in rob["methods"] if m in methods):
        for task in (t for t in rob["tasks"] if t in tasks):
            for pert in rob["perturbations"]:
                r.cell(r.results["robustness"], [method, task, pert], task,
                       lambda m=method, t=task, x=pert: r.evaluate(m, t, x), ("train", trained_by(method), task))


def queue_heterogeneous(r: CellRun, task: str) -> None:
    """The heterogeneous-data rows on `task` and the router traces of those whose router was trained."""
    r.hetero_task = task
    for row in heterogeneous.ROWS:
        r.cell(r.results.setdefault("heterogeneous", {}), [task, row], task,
               lambda x=row: heterogeneous.evaluate_row(r.work, r.protocol, task, r.setting_of(task), x),
               ("heterogeneous",))
    for row in heterogeneous.ROUTED:
        r.cell(r.results.setdefault("heterogeneous_router", {}), [task, row], task,
               lambda x=row: heterogeneous.router_weights(r.work, r.protocol, task, r.setting_of(task), x),
               ("heterogeneous",))


def queue_diagnostics(r: CellRun, methods: list[str], tasks: list[str]) -> None:
    """The router weights of each of `methods` traced in `ROUTER_TRACES` (HemiDiff, its retrained router) over one
    episode per task, nominal and, on the robustness tasks, under each robustness perturbation."""
    rob = r.protocol["robustness"]
    for method in (m for m in ROUTER_TRACES if m in methods):
        for task in tasks:
            for pert in [None, *(rob["perturbations"] if task in rob["tasks"] else [])]:
                r.cell(r.results.setdefault(ROUTER_TRACES[method], {}), [task, pert or "nominal"], task,
                       lambda m=method, t=task, x=pert: r.diagnose(m, t, x), ("train", trained_by(method), task))


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    args, invocation = parse_args(argv), provenance.start("reproduce", argv)
    os.environ.setdefault("MUJOCO_GL", "egl")
    if args.jobs > 1:  # runs at once share the cores; more threads than cores each slows every one of them
        os.environ.setdefault("OMP_NUM_THREADS", str(max(1, (os.cpu_count() or 1) // args.jobs)))
    protocol, name = load_protocol(args.protocol)
    tasks = [t for t in protocol["tasks"] if not args.tasks or t in args.tasks]
    methods = [m for m in protocol["methods"] if not args.methods or m in args.methods]
    work = (args.workdir or Path("runs/reproduce") / name).resolve()
    out = args.results or BENCHMARKS / "results" / "reproduce" / name
    out.mkdir(parents=True, exist_ok=True)
    if args.report_only:
        return rebuild_reports(out, name)
    if args.calibrate:
        return calibrate(work, protocol, name, tasks, out, invocation)
    if args.budget:
        return project_budget(work / "budget", protocol, name, tasks, methods, out, invocation, args.jobs)

    r = CellRun(work, protocol, name, out, load_ledger(out, name, protocol, tasks, methods), invocation)
    if "main" in args.stages:
        queue_main(r, methods, tasks)
    if "robustness" in args.stages:
        queue_robustness(r, methods, tasks)
    hetero = protocol.get("heterogeneous")
    if hetero and hetero["task"] in tasks and "hemidiff" in methods and "heterogeneous" in args.stages:
        queue_heterogeneous(r, hetero["task"])
    if "diagnostics" in args.stages:
        queue_diagnostics(r, methods, tasks)
    r.run_pending(args.jobs)
    r.save("report regenerated")
    if r.failed:
        sys.exit("reproduce: these cells failed (rerun the same command to retry them):\n  " + "\n  ".join(r.failed))


if __name__ == "__main__":
    main()
