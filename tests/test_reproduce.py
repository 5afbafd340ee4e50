"""benchmarks/reproduce.py: Wilson intervals, target verdicts in the report, and an end-to-end micro run (slow)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from reproduce.report import markdown, targets
from reproduce.stats import summarize, wilson


def test_wilson_interval():
    low, high = wilson(5, 10)
    assert low == pytest.approx(0.2366, abs=1e-4) and high == pytest.approx(0.7634, abs=1e-4)
    assert wilson(0, 50)[0] == 0.0 and 0.0 < wilson(0, 50)[1] < 0.08
    assert wilson(50, 50)[1] == pytest.approx(1.0) and wilson(50, 50)[0] > 0.92
    assert summarize([True, False, False, True]) == {
        "n": 4,
        "successes": 2,
        "success_rate": 0.5,
        "ci95": list(wilson(2, 4)),
    }


def _synthetic(rates: dict[str, float], dropped: dict[str, float]) -> dict:
    """A results dict in the runner's schema with made-up rates (a fixture for the report, not a result)."""
    protocol = json.loads((ROOT / "benchmarks" / "protocols" / "micro.json").read_text())
    task = protocol["tasks"][0]
    cell = lambda r: {**summarize([True] * round(50 * r) + [False] * (50 - round(50 * r)))}
    return {
        "protocol": "micro",
        "protocol_settings": protocol,
        "machine": "test",
        "tasks": [task],
        "methods": list(rates),
        "settings": {task: {"difficulty": "easy", "demos": 2, "steps": 2, "source": "protocol default"}},
        "cells": {m: {task: cell(r)} for m, r in rates.items()},
        "robustness": {m: {task: {"modality_dropped": cell(r)}} for m, r in dropped.items()},
        "diagnostics": {},
    }


def test_report_flags_missed_targets():
    results = _synthetic(
        {"expert_rgb": 0.5, "feature_concat": 0.5, "hemidiff": 0.56}, {"feature_concat": 0.3, "hemidiff": 0.5}
    )
    verdicts = {r["target"].split(":")[0].split(" (")[0]: r["holds"] for r in targets(results)}
    assert verdicts["HemiDiff >= best single expert"] is False
    assert verdicts["HemiDiff >= Feature Concat + 8 points"] is False
    assert verdicts["LiftTray-v0, modality_dropped"] is True  # loses 6 points vs Feature Concat's 20
    report = markdown(results)
    assert "**NO**" in report and "Where HemiDiff falls short" in report
    good = _synthetic(
        {"expert_rgb": 0.4, "feature_concat": 0.4, "hemidiff": 0.6}, {"feature_concat": 0.1, "hemidiff": 0.5}
    )
    assert all(r["holds"] for r in targets(good)) and "falls short" not in markdown(good)


def _run(work: Path, results: Path, *extra: str) -> str:
    cmd = [
        sys.executable,
        str(ROOT / "benchmarks" / "reproduce.py"),
        "--micro",
        "--workdir",
        str(work),
        "--results",
        str(results),
        *extra,
    ]
    done = subprocess.run(cmd, cwd=ROOT, check=False, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    return done.stdout


@pytest.mark.slow
def test_micro_end_to_end_and_resume(tmp_path):
    work, out = tmp_path / "work", tmp_path / "results"
    _run(work, out)
    results = json.loads((out / "results.json").read_text())
    task = "LiftTray-v0"
    for method in ("diffusion", "hemidiff"):
        c = results["cells"][method][task]
        assert c["n"] == 1 and len(c["per_episode"]) == 1 and c["seeds"] == [100000]
        assert 0 <= c["ci95"][0] <= c["success_rate"] <= c["ci95"][1] <= 1
        assert c["setting"] == {"difficulty": "easy", "demos": 2, "steps": 2}
        assert (work / c["checkpoint"] / "model.safetensors").exists()
        dropped = results["robustness"][method][task]["modality_dropped"]
        assert dropped["n"] == 1 and "pointcloud" in dropped["env_modalities"]
    assert results["cells"]["diffusion"][task]["env_modalities"] == ["rgb"]
    diag = results["diagnostics"][task]
    assert diag["expert_names"] == ["rgb", "pointcloud", "semantic", "tactile"]
    for arm in ("left", "right"):
        assert sum(diag["router_weights_mean"][arm].values()) == pytest.approx(1.0, abs=1e-4)
        assert all(len(c[arm]) == 4 for c in diag["chunks"])
    assert len(diag["expert_cosine_mean"]) == 6 and all(-1 <= v <= 1 for v in diag["expert_cosine_mean"].values())
    report = (out / "report.md").read_text()
    assert (
        "| DP (LeRobot diffusion, RGB) | 0% [0, 79] (n=1) |" in report
        or "| DP (LeRobot diffusion, RGB) | 100%" in report
    )
    assert report.count("| HemiDiff (full) |") == 2  # success table and robustness table
    assert "## Targets" in report
    for png in ("success.png", "robustness.png", "router_weights.png"):
        assert (out / png).stat().st_size > 1000

    # A rerun redoes nothing; dropping one robustness cell reruns only that evaluation, not the training.
    trained = sorted((work / "train").rglob("model.safetensors"))
    stamps = [p.stat().st_mtime for p in trained]
    rerun = _run(work, out)
    assert rerun.count("done, skipped") == 5 and "reproduce: report regenerated" in rerun  # 2+2 evals, diagnostics
    assert json.loads((out / "results.json").read_text())["cells"] == results["cells"]
    del results["robustness"]["hemidiff"][task]["modality_dropped"]
    (out / "results.json").write_text(json.dumps(results))
    log = _run(work, out)
    assert (
        "hemidiff / LiftTray-v0 done, skipped" in log and "reproduce: hemidiff / LiftTray-v0 / modality_dropped" in log
    )
    assert log.count("done, skipped") == 4  # the other four cells
    assert [p.stat().st_mtime for p in trained] == stamps
    assert json.loads((out / "results.json").read_text())["robustness"]["hemidiff"][task]["modality_dropped"]["n"] == 1

    # Calibration reuses the diffusion checkpoint of the same setting (one evaluation); the chosen setting then
    # feeds the main run, whose cells (same setting) stay done.
    _run(work, out, "--calibrate")
    cal = json.loads((out / "calibration.json").read_text())
    run = cal["runs"][task]["easy_2demos_2steps"]
    assert run["n"] == 1 and run["setting"] == {"difficulty": "easy", "demos": 2, "steps": 2}
    assert cal["chosen"][task]["key"] == "easy_2demos_2steps"
    assert cal["chosen"][task]["in_target"] is (0.2 <= run["success_rate"] <= 0.7)
    assert "| LiftTray-v0 | easy | 2 | 2 |" in (out / "calibration.md").read_text()
    assert [p.stat().st_mtime for p in trained] == stamps
    assert _run(work, out).count("done, skipped") == 5
    assert json.loads((out / "results.json").read_text())["settings"][task]["source"] == "calibration"
