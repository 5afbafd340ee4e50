"""HemiDiff, LeRobot `act` and LeRobot `diffusion` on LeRobot's ALOHA simulation (gym-aloha), through the public CLIs.

    .venv/bin/python -m benchmarks.aloha --protocol aloha_cpu [--tasks AlohaTransferCube-v0] [--methods hemidiff act]
    .venv/bin/python -m benchmarks.aloha --protocol aloha_cpu --budget    # measure unit costs, project the wall time
    .venv/bin/python -m benchmarks.aloha --protocol aloha_cpu --report-only      # rebuild the report from the ledger
    .venv/bin/python -m benchmarks.aloha --protocol aloha_micro --workdir /tmp/w --results /tmp/r   # test-sized

Per task, `hemidiff-aloha-demos` records the protocol's scripted demonstrations (video, 480x640 `top` camera, like the
hub's ALOHA sim datasets); every method trains with `lerobot-train --config_path=<the protocol's config>` on that one
dataset for the same number of steps and is evaluated with `lerobot-eval --env.type=aloha` (LeRobot's own env
config) on the same seeds, through `benchmarks.aloha_eval` (gym-aloha draws only the camera its env returns: the
same observations at a third of the cost). The report pairs HemiDiff with each baseline per task and pooled (exact McNemar).
Resumable: a cell in ledger.json is never redone and a crashed training resumes from its last checkpoint. Writes
ledger.json and report.md under benchmarks/results/aloha/<protocol>/ after every cell (commit that folder yourself).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

from lerobot_hemidiff.aloha.tasks import IMAGE_SIZE, get_task, size_flags

from . import provenance
from .reproduce import cells, records
from .reproduce.stats import mcnemar_exact, summarize

HERE = Path(__file__).parent
PROTOCOLS = HERE / "protocols"
ALOHA_DEMOS = (sys.executable, "-m", "lerobot_hemidiff.cli.aloha_demos")
ALOHA_EVAL = (sys.executable, "-m", "benchmarks.aloha_eval")
"""lerobot-eval with gym-aloha rendering only the camera its env returns (`benchmarks.aloha_eval`)."""
PROBE = {"demos": 2, "steps": 20}
"""What `--budget` runs per task (demos) and per method (training steps, then one evaluation episode)."""
BASELINES = ("act", "diffusion")
"""The methods HemiDiff is paired with."""
ANCHORS = (
    "Published anchors (other data, budgets and image sizes, not comparable one to one): ACT about 90% on transfer "
    "cube and 50% on insertion from 50 scripted demonstrations (ACT's repository); LeRobot's ACT checkpoint 87.6% on "
    "transfer cube from human data over 500 episodes (its model card); LeRobot diffusion on ALOHA 2-10% in users' "
    "reports (LeRobot issues 502, 1978)."
)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--protocol", default="aloha_cpu", help="aloha_cpu, aloha_micro, or a protocol JSON path")
    parser.add_argument("--tasks", nargs="+", help="subset of the protocol's tasks")
    parser.add_argument("--methods", nargs="+", help="subset of the protocol's methods")
    parser.add_argument("--report-only", action="store_true", help="rebuild report.md from ledger.json, run nothing")
    parser.add_argument("--budget", action="store_true",
                        help=f"record {PROBE['demos']} demos per task, train each method {PROBE['steps']} steps and "
                             "evaluate one full episode, project the protocol's wall time to budget.json, exit")
    parser.add_argument("--workdir", type=Path, help="datasets, checkpoints, logs (default runs/aloha/<protocol>)")
    parser.add_argument("--results", type=Path, help="results folder (default benchmarks/results/aloha/<protocol>)")
    return parser.parse_args(argv)


def load_protocol(name: str) -> tuple[str, dict]:
    path = Path(name) if name.endswith(".json") else PROTOCOLS / f"{name}.json"
    if not path.exists():
        known = sorted(p.stem for p in PROTOCOLS.glob("aloha_*.json"))
        raise SystemExit(f"benchmarks.aloha: no protocol {name!r} ({path}); known: {known}")
    protocol = json.loads(path.read_text())
    for task in protocol["tasks"]:
        get_task(task)
    if tuple(protocol["demos"]["image_size"]) != IMAGE_SIZE and not protocol["eval"].get("observed_camera_only"):
        raise SystemExit(f"benchmarks.aloha: protocol {name!r} records its demos at {protocol['demos']['image_size']}, "
                         f"which gym-aloha renders only through benchmarks.aloha_eval: set its eval's "
                         f"observed_camera_only to true (plain lerobot-eval observes {list(IMAGE_SIZE)})")
    return path.stem, protocol


def demos(work: Path, protocol: dict, task: str) -> Path:
    """The task's scripted demonstrations (recorded once; a crashed recording is redone from scratch)."""
    d = protocol["demos"]
    root = work / "data" / f"{task}_{d['episodes']}demos_{d['image_size'][0]}x{d['image_size'][1]}"
    if (root / "meta" / "info.json").exists() and (root / ".complete").exists():
        return root
    shutil.rmtree(root, ignore_errors=True)
    cmd = [*ALOHA_DEMOS, "--task", task, "--num-episodes", str(d["episodes"]), "--root", str(root),
           "--repo-id", f"local/{root.name}", "--seed", str(d["seed"]), "--image-size", *map(str, d["image_size"])]
    if d.get("max_steps"):
        cmd += ["--max-steps", str(d["max_steps"])]
    if d.get("keep_failures"):
        cmd.append("--keep-failures")
    cells.run(cmd, work / "logs" / f"demos_{root.name}.log")
    (root / ".complete").write_text("")
    return root


def evaluate(work: Path, protocol: dict, method: str, task: str, checkpoint: Path) -> dict:
    """lerobot-eval of one checkpoint with LeRobot's own ALOHA env config on the protocol's seeds."""
    e = protocol["eval"]
    out = work / "eval" / f"{method}__{task}"
    shutil.rmtree(out, ignore_errors=True)
    cmd = [*(ALOHA_EVAL if e.get("observed_camera_only") else cells.LEROBOT_EVAL), f"--policy.path={checkpoint}",
           "--env.type=aloha", f"--env.task={task}",
           f"--eval.n_episodes={e['episodes']}", "--eval.batch_size=1", f"--seed={e['seed']}",
           f"--policy.device={protocol['train']['device']}", f"--output_dir={out}"]
    if e.get("episode_length"):
        cmd.append(f"--env.episode_length={e['episode_length']}")
    height, width = protocol["demos"]["image_size"]
    if (height, width) != IMAGE_SIZE:  # the size the demos were recorded at (load_protocol: observed_camera_only)
        cmd += size_flags(height, width)
    span = records.Span()
    seconds = cells.run(cmd, work / "logs" / f"eval_{out.name}.log")
    info = json.loads((out / "eval_info.json").read_text())
    successes = [bool(s) for task_info in info["per_task"] for s in task_info["metrics"]["successes"]]
    return {**summarize(successes), "per_episode": successes, "seeds": [e["seed"] + i for i in range(e["episodes"])],
            "eval_seconds": round(seconds, 1), "provenance": records.cell(checkpoint, span)}


def seconds_per_step(train_log: Path) -> float:
    """Seconds per training step (update + data) of lerobot-train's last logged interval."""
    logged = [line for line in train_log.read_text().splitlines() if "updt_s:" in line]
    if not logged:
        raise ValueError(f"{train_log} logs no training step (updt_s)")
    fields = dict(part.split(":", 1) for part in logged[-1].split() if ":" in part)
    return float(fields["updt_s"]) + float(fields["data_s"])


def budget(work: Path, protocol: dict, tasks: list[str], methods: list[str], out: Path, invocation) -> dict:
    """Unit costs on this machine (demo episode, training step, evaluation episode of full length) and the
    protocol's projected wall time, written to budget.json."""
    probe = {**protocol, "steps": PROBE["steps"], "demos": {**protocol["demos"], "episodes": PROBE["demos"]},
             "eval": {**protocol["eval"], "episodes": 1, "episode_length": None}}
    work = work / "budget"
    units: dict = {"demo_episode_s": {}, "train_step_s": {}, "eval_episode_s": {}}
    for task in tasks:
        start = time.monotonic()
        demos(work, probe, task)
        units["demo_episode_s"][task] = round((time.monotonic() - start) / PROBE["demos"], 1)
        print(f"aloha budget: {task} demos {units['demo_episode_s'][task]} s/episode", flush=True)
    task = tasks[0]
    for method in methods:
        train_out = work / "train" / f"{method}__{task}"
        config = provenance.ROOT / protocol["configs"][method]
        checkpoint, _ = cells.lerobot_train(work, probe, train_out, PROBE["steps"], [f"--config_path={config}"],
                                            demos(work, probe, task))
        units["train_step_s"][method] = round(seconds_per_step(work / "logs" / f"train_{train_out.name}.log"), 3)
        units["eval_episode_s"][method] = evaluate(work, probe, method, task, checkpoint)["eval_seconds"]
        print(f"aloha budget: {method} {units['train_step_s'][method]} s/step, {units['eval_episode_s'][method]} s "
              "per evaluation episode", flush=True)
    n_tasks, d, e = len(protocol["tasks"]), protocol["demos"]["episodes"], protocol["eval"]["episodes"]
    projected = {
        "demos_s": round(sum(units["demo_episode_s"].get(t, max(units["demo_episode_s"].values())) * d
                             for t in protocol["tasks"])),
        **{f"{m}_train_s": round(units["train_step_s"][m] * protocol["steps"] * n_tasks) for m in methods},
        **{f"{m}_eval_s": round(units["eval_episode_s"][m] * e * n_tasks) for m in methods},
    }
    projected["total_h"] = round(sum(projected.values()) / 3600, 1)
    result = {"units": units, "projected": projected, "probe": PROBE, "probed_task": task,
              "note": "an evaluation episode is timed at full length (a failure); successes end earlier",
              "provenance": invocation.finish()}
    (out / "budget.json").write_text(json.dumps(result, indent=2))
    print(json.dumps(projected, indent=2))
    return result


def paired(ledger: dict, tasks: list[str]) -> list[dict]:
    """HemiDiff against each baseline, per task and pooled over the tasks where both were evaluated."""
    rows = []
    for baseline in BASELINES:
        both = [t for t in tasks if {"hemidiff", baseline} <= set(ledger["cells"].get(t, {}))]
        outcomes = {t: [ledger["cells"][t][m]["per_episode"] for m in ("hemidiff", baseline)] for t in both}
        rows += [{"baseline": baseline, "task": t, **mcnemar_exact(*outcomes[t])} for t in both]
        if len(both) > 1:
            pooled = [sum((outcomes[t][i] for t in both), []) for i in (0, 1)]
            rows.append({"baseline": baseline, "task": "pooled", **mcnemar_exact(*pooled)})
    return rows


def report(name: str, protocol: dict, ledger: dict) -> str:
    """The Markdown report: what was run, success per method and task, the paired tests, the anchors."""
    d, e = protocol["demos"], protocol["eval"]
    lines = [
        f"# HemiDiff on LeRobot's ALOHA simulation: protocol `{name}`", "",
        protocol["description"], "",
        f"- Demonstrations: {d['episodes']} scripted episodes per task (seeds from {d['seed']}), `top` camera at "
        f"{d['image_size'][0]}x{d['image_size'][1]}, mp4 (`hemidiff-aloha-demos`).",
        f"- Training: {protocol['steps']} steps per method ({', '.join(protocol['configs'][m] for m in protocol['methods'])}).",
        "- Evaluation: `lerobot-eval --env.type=aloha`" + (" (through `benchmarks.aloha_eval`: gym-aloha draws only "
        "`top`, the same observations)" if e.get("observed_camera_only") else "") + f", {e['episodes']} episodes per task on seeds {e['seed']}.."
        f"{e['seed'] + e['episodes'] - 1}" + (f", cut to {e['episode_length']} steps" if e.get("episode_length") else
                                             " (400 steps, LeRobot's default)") + ".",
        "", "| method | " + " | ".join(protocol["tasks"]) + " |", "|---|" + "---|" * len(protocol["tasks"]),
    ]
    for method in protocol["methods"]:
        row = []
        for task in protocol["tasks"]:
            cell = ledger["cells"].get(task, {}).get(method)
            row.append(f"{cell['successes']}/{cell['n']} ({cell['success_rate']:.0%}, 95% CI "
                       f"{cell['ci95'][0]:.0%}-{cell['ci95'][1]:.0%})" if cell else "not run")
        lines.append(f"| {method} | " + " | ".join(row) + " |")
    tests = paired(ledger, protocol["tasks"])
    if tests:
        lines += ["", "Paired on the same seeds, exact McNemar (two-sided):", "",
                  "| HemiDiff vs | task | only HemiDiff solved | only the baseline solved | p |", "|---|---|---|---|---|"]
        lines += [f"| {t['baseline']} | {t['task']} | {t['a_only']} | {t['b_only']} | {t['p_value']:.3g} |"
                  for t in tests]
    lines += ["", ANCHORS, ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    name, protocol = load_protocol(args.protocol)
    work = args.workdir or provenance.ROOT / "runs" / "aloha" / name
    out = args.results or provenance.ROOT / "benchmarks" / "results" / "aloha" / name
    out.mkdir(parents=True, exist_ok=True)
    ledger_path = out / "ledger.json"
    ledger = json.loads(ledger_path.read_text()) if ledger_path.exists() else {"protocol": name, "cells": {}}
    invocation = provenance.start(f"aloha_{name}", sys.argv[1:] if argv is None else argv, module="aloha")

    def save() -> None:
        ledger["protocol_config"], ledger["provenance"] = protocol, invocation.finish()
        ledger_path.write_text(json.dumps(ledger, indent=2))
        (out / "report.md").write_text(report(name, protocol, ledger))

    if args.budget:
        budget(work, protocol, args.tasks or protocol["tasks"], args.methods or protocol["methods"], out, invocation)
        return
    if not args.report_only:
        for task in args.tasks or protocol["tasks"]:
            get_task(task)
            data = demos(work, protocol, task)
            for method in args.methods or protocol["methods"]:
                if method in ledger["cells"].get(task, {}):
                    continue
                config = provenance.ROOT / protocol["configs"][method]
                train_out = work / "train" / f"{method}__{task}"
                checkpoint, seconds = cells.lerobot_train(
                    work, protocol, train_out, protocol["steps"], [f"--config_path={config}"], data
                )
                result = evaluate(work, protocol, method, task, checkpoint)
                ledger["cells"].setdefault(task, {})[method] = {**result, "train_seconds": seconds}
                save()
                print(f"aloha: {task} {method}: {result['successes']}/{result['n']}", flush=True)
    save()
    print((out / "report.md").read_text())


if __name__ == "__main__":
    main()
