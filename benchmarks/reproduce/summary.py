"""The runner's results in the benchmarks' shared schema (`benchmarks.schema`): one section per kind of run, in the
protocol's results folder (`results.json`, `report.md`), beside the runner's own files (`ledger.json` and the full
report `claims.md`, `calibration.json`, `budget.json`).

Each section is built from one of the runner's files and carries the provenance stored in it (the invocation that
last wrote it), so `--report-only` can rebuild every section without running anything.
"""

from __future__ import annotations

import json
from pathlib import Path

from .. import schema
from .methods import METHODS
from .report import mean_success

TITLE = "Paper-claims benchmark"


def _rate(cell: dict | None) -> dict:
    if not cell:
        return {}
    low, high = cell["ci95"]
    return {"rate": 100 * cell["success_rate"], "low": 100 * low, "high": 100 * high, "n": cell["n"]}


def calibration_section(calibration: dict) -> dict:
    blind, rgb = calibration["methods"]
    rows = []
    for task, runs in calibration["runs"].items():
        chosen = calibration["chosen"].get(task, {})
        for key, run in runs.items():
            s = run["setting"]
            b, r = _rate(run.get(blind)), _rate(run.get(rgb))
            rows.append({"task": task, **s, "batch_size": run["batch_size"], "blind": b.get("rate"), "blind_n": b.get("n"),
                         "rgb": r.get("rate"), "rgb_n": r.get("n"),
                         "chosen": ("yes" if chosen.get("in_target") else "closest") if chosen.get("key") == key else ""})
    low, high = calibration["target"]
    return schema.section(
        "calibration", "Calibration: blind vs camera LeRobot diffusion per task and setting",
        [schema.column("task"), schema.column("difficulty"), schema.column("demos"), schema.column("steps"),
         schema.column("batch_size", "batch"), schema.column("blind", "blind success %", "{blind:.0f} (n={blind_n})"),
         schema.column("rgb", "RGB success %", "{rgb:.0f} (n={rgb_n})"), schema.column("chosen")],
        rows, provenance=calibration["provenance"],
        description=(f"A setting is chosen when the blind policy scores at most {100 * calibration['blind_max']:.0f}% "
                     f"and the camera policy {100 * low:.0f}-{100 * high:.0f}%; `calibration.md` has the intervals."),
        settings={"difficulties": calibration.get("difficulties", {})},
    )


def budget_section(budget: dict) -> dict:
    rows = [{"stage": r["stage"], "runs": r["count"], "hours": r["seconds"] / 3600} for r in budget["rows"]]
    rows.append({"stage": "total", "runs": None, "hours": sum(r["hours"] for r in rows)})
    if budget.get("jobs", 1) > 1:
        rows.append({"stage": f"wall time with --jobs {budget['jobs']}", "runs": None,
                     "hours": rows[-1]["hours"] / budget["jobs"]})
    return schema.section(
        "budget", "Projected wall time from probed rates",
        [schema.column("stage"), schema.column("runs"), schema.column("hours", fmt="{hours:.2f}")],
        rows, provenance=budget["provenance"], extra={"rates": budget["rates"]},
        description="`budget.md` has the measured rates (evaluation rates are upper bounds).",
    )


def success_section(results: dict) -> dict:
    tasks = results["tasks"]
    rows = []
    for name in results["methods"]:
        cells = results["cells"].get(name, {})
        row = {"method": METHODS[name].label, "mean": None if (m := mean_success(results, name)) is None else 100 * m}
        for i, task in enumerate(tasks):
            rate = _rate(cells.get(task))
            row[f"t{i}"], row[f"t{i}_low"], row[f"t{i}_high"] = rate.get("rate"), rate.get("low"), rate.get("high")
        rows.append(row)
    columns = [schema.column("method")] + [
        schema.column(f"t{i}", task, f"{{t{i}:.0f}} [{{t{i}_low:.0f}}, {{t{i}_high:.0f}}]") for i, task in enumerate(tasks)
    ] + [schema.column("mean", "mean %", "{mean:.1f}")]
    return schema.section(
        "success", "Success per task (%, 95% Wilson interval)", columns, rows, provenance=results["provenance"],
        settings=results.get("settings", {}),
        description="`claims.md` has the paired tests, robustness, heterogeneous data, targets and diagnostics.",
    )


def write(out: Path, protocol: str, *sections: dict) -> None:
    """Replace `sections` in the protocol's shared-schema result in `out`."""
    schema.merge(out, f"reproduce/{protocol}", f"{TITLE}: `{protocol}` protocol", *sections)


def rebuild(out: Path, protocol: str) -> None:
    """Every section whose source file is in `out` (calibration.json, budget.json, ledger.json)."""
    sources = {"calibration.json": calibration_section, "budget.json": budget_section, "ledger.json": success_section}
    sections = [build(json.loads((out / f).read_text())) for f, build in sources.items() if (out / f).exists()]
    if sections:
        write(out, protocol, *sections)
