"""Wall-time projection of a protocol from rates measured on this machine (`python -m benchmarks.reproduce --budget`).

Probes, per policy the protocol trains: a few scripted demos, a short `lerobot-train` run (seconds per update from
its log, start-up from the rest of its wall time) and a short `lerobot-eval` of that untrained checkpoint (seconds
per episode from `eval_info.json`; an untrained policy runs every episode to the step limit, so this is the upper
bound). The projection multiplies those rates by the protocol's counts: calibration grid, trainings, router
retrainings, evaluations, robustness reruns, heterogeneous data, diagnostics. A method built on another's policy
(`methods.built_on`: a single expert, an ablation, a retrained router) is projected at that method's rates.
"""

from __future__ import annotations

import re
import time
from pathlib import Path

from . import cells, heterogeneous
from .methods import METHODS, built_on, trained_by
from .report import ROUTER_TRACES

PROBE_DEMOS = 3
PROBE_STEPS = 20
PROBE_EPISODES = 2
STEP_LOG = re.compile(r"updt_s:([0-9.]+) data_s:([0-9.]+)")


def training_rate(log: Path, wall: float, steps: int) -> dict:
    """Seconds per update (update + data, the last logged window) and start-up seconds of one lerobot-train run."""
    windows = STEP_LOG.findall(log.read_text())
    if not windows:
        raise RuntimeError(f"no 'updt_s:... data_s:...' line in {log}; cannot measure seconds per step")
    step = sum(map(float, windows[-1]))
    return {"step_s": round(step, 4), "startup_s": round(max(0.0, wall - steps * step), 1)}


def probed(protocol: dict, methods: list[str], calibration_methods: list[str]) -> list[str]:
    """The policies whose rates `project` needs: the calibration's, those `methods` are built on, and Feature Concat
    for the heterogeneous stage (it trains one on the paired demos)."""
    heterogeneous = ["feature_concat"] if protocol.get("heterogeneous") and "hemidiff" in methods else []
    return list(dict.fromkeys([*calibration_methods, *(built_on(m) for m in methods), *heterogeneous]))


def probe(work: Path, protocol: dict, task: str, trained: list[str]) -> dict:
    """Measured rates for `task` and each method in `trained` (every run under `work`, deleted afterwards)."""
    setting = {"difficulty": protocol["difficulty"], "demos": PROBE_DEMOS, "steps": PROBE_STEPS}
    probe_protocol = {**protocol, "train": {**protocol["train"], "save_freq": PROBE_STEPS}}
    start = time.monotonic()
    cells.demos(work, probe_protocol, task, setting["difficulty"], PROBE_DEMOS)
    rates = {"demo_s": round((time.monotonic() - start) / PROBE_DEMOS, 2), "train": {}, "eval": {}}
    for method in trained:
        start = time.monotonic()
        checkpoint, _ = cells.train(work, probe_protocol, method, task, setting)
        log = work / "logs" / f"train_{checkpoint.parent.parent.parent.name}.log"
        rates["train"][method] = training_rate(log, time.monotonic() - start, PROBE_STEPS)
        result = cells.evaluate(work, probe_protocol, method, task, checkpoint, setting["difficulty"], PROBE_EPISODES)
        episode = result["episode_seconds"]
        rates["eval"][method] = {
            "episode_s": round(episode, 2),
            "startup_s": round(max(0.0, result["eval_seconds"] - PROBE_EPISODES * episode), 1),
        }
    return rates


def _train_s(rates: dict, method: str, steps: int) -> float:
    r = rates["train"][built_on(method)]
    return r["startup_s"] + steps * r["step_s"]


def _eval_s(rates: dict, method: str, episodes: int) -> float:
    r = rates["eval"][built_on(method)]
    return r["startup_s"] + episodes * r["episode_s"]


def project(protocol: dict, rates: dict[str, dict], methods: list[str], calibration_methods: list[str]) -> list[dict]:
    """Projected seconds per stage: rows {stage, count, seconds}; the calibration's worst case tries its whole grid."""
    grid, episodes = protocol["calibration"]["grid"], protocol["eval"]["episodes"]
    calibrated = set(calibration_methods)
    rows = []
    for task, r in rates.items():
        demos = max(s["demos"] for s in grid)
        rows.append({"stage": f"{task}: {demos} demos", "count": demos, "seconds": demos * r["demo_s"]})
        cal = [(s, m) for s in grid for m in calibration_methods]
        rows.append({
            "stage": f"{task}: calibration, whole grid (first setting only: "
                     f"{sum(_train_s(r, m, grid[0]['steps']) for m in calibration_methods) / 3600:.2f} h)",
            "count": len(cal),
            "seconds": sum(_train_s(r, m, s["steps"]) + _eval_s(r, m, protocol["calibration"]["eval_episodes"])
                           for s, m in cal),
        })
        steps = max(s["steps"] for s in grid)
        retrained = sorted({trained_by(m) for m in methods if METHODS[trained_by(m)].retrains_router_of})
        trainings = sorted({trained_by(m) for m in methods} - calibrated - set(retrained))
        rows.append({"stage": f"{task}: trainings {trainings} at {steps} steps", "count": len(trainings),
                     "seconds": sum(_train_s(r, m, steps) for m in trainings)})
        if retrained:  # at the full training's rate: an upper bound (the frozen experts take no backward pass)
            router_steps = protocol["router_retraining"]["steps"]
            rows.append({"stage": f"{task}: router retrainings {retrained} at {router_steps} steps",
                         "count": len(retrained), "seconds": sum(_train_s(r, m, router_steps) for m in retrained)})
        rows.append({"stage": f"{task}: nominal evaluations, {episodes} episodes", "count": len(methods),
                     "seconds": sum(_eval_s(r, m, episodes) for m in methods)})
    rob = protocol["robustness"]
    for task in (t for t in rob["tasks"] if t in rates):
        count = [m for m in rob["methods"] if m in methods for _ in rob["perturbations"]]
        rows.append({"stage": f"{task}: robustness, {episodes} episodes", "count": len(count),
                     "seconds": sum(_eval_s(rates[task], m, episodes) for m in count)})
    h = protocol.get("heterogeneous")
    if h and h["task"] in rates and "hemidiff" in methods:
        r, steps = rates[h["task"]], max(s["steps"] for s in grid)
        demos, evaluations = max(s["demos"] for s in grid), len(heterogeneous.ROWS)
        paired = demos // h["paired_ratio"]
        rows.append({  # each expert and each router at the 3-expert HemiDiff rate: an upper bound
            "stage": f"{h['task']}: heterogeneous data ({demos} + 2 x {paired} demos, 2 experts, Feature Concat, "
                     f"{len(heterogeneous.ROUTED)} routers, {evaluations} evaluations)",
            "count": evaluations,
            "seconds": (demos + 2 * paired) * r["demo_s"] + 2 * _train_s(r, "hemidiff", steps)
            + _train_s(r, "feature_concat", steps) + len(heterogeneous.ROUTED) * _train_s(r, "hemidiff", h["router_steps"])
            + evaluations * _eval_s(r, "hemidiff", episodes),
        })
    traced = [m for m in ROUTER_TRACES if m in methods]
    if traced:  # in-process rollouts: one episode per task and case, no start-up
        cases = {t: 1 + (len(rob["perturbations"]) if t in rob["tasks"] else 0) for t in rates}
        rows.append({"stage": f"diagnostics: one episode per task and case of {traced}",
                     "count": len(traced) * sum(cases.values()),
                     "seconds": sum(n * rates[t]["eval"][built_on(m)]["episode_s"] for t, n in cases.items()
                                    for m in traced)})
    return [{**row, "seconds": round(row["seconds"])} for row in rows]


def markdown(budget: dict) -> str:
    """The projection as a table, with the rates it comes from."""
    total = sum(r["seconds"] for r in budget["rows"])
    out = [
        f"# Wall-time projection of the `{budget['protocol']}` protocol",
        "",
        (
            f"Machine: {budget['machine']}; load average before/after the probes {budget['load']}. Rates from "
            f"{PROBE_STEPS}-step trainings and {PROBE_EPISODES}-episode evaluations of untrained checkpoints "
            "(`python -m benchmarks.reproduce --budget`); evaluation rates are upper bounds (every episode runs to "
            "its step limit)."
        ),
        *(["", f"Note: {budget['note']}."] if budget.get("note") else []),
        "",
        "| stage | runs | hours |",
        "|---|---|---|",
        *(f"| {r['stage']} | {r['count']} | {r['seconds'] / 3600:.2f} |" for r in budget["rows"]),
        f"| **total** | | **{total / 3600:.2f}** |",
        *([(f"| **wall time with `--jobs {budget['jobs']}`** (the runs spread over {budget['jobs']} workers, each "
            f"at the probed {budget['threads']}-thread rates) | | **{total / budget['jobs'] / 3600:.2f}** |")]
          if budget.get("jobs", 1) > 1 else []),
        "",
        "| task | policy | s per update | training start-up s | s per evaluation episode | evaluation start-up s |",
        "|---|---|---|---|---|---|",
    ]
    for task, r in budget["rates"].items():
        for m, t in r["train"].items():
            e = r["eval"][m]
            out.append(f"| {task} | {m} | {t['step_s']} | {t['startup_s']} | {e['episode_s']} | {e['startup_s']} |")
    return "\n".join(out) + "\n"
