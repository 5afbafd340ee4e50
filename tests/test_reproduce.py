"""benchmarks.reproduce: Wilson intervals, target verdicts in the report, and an end-to-end micro run (slow)."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

from benchmarks import schema
from benchmarks.reproduce import budget
from benchmarks.reproduce.methods import eval_flags, modalities_of, trained_by
from benchmarks.reproduce.report import failed_modality_paired, heterogeneous_paired, markdown, paired, targets
from benchmarks.reproduce.stats import mcnemar_exact, summarize, wilson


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


def test_exact_mcnemar_counts_discordant_pairs_and_gives_the_binomial_p_value():
    assert mcnemar_exact([1, 1, 1, 0, 0], [0, 0, 0, 0, 1]) == {"a_only": 3, "b_only": 1, "p_value": 0.625}
    assert mcnemar_exact([True] * 10 + [False] * 40, [False] * 50)["p_value"] == pytest.approx(2 / 2**10)
    assert mcnemar_exact([1, 0], [1, 0]) == {"a_only": 0, "b_only": 0, "p_value": 1.0}
    with pytest.raises(ValueError, match="same episodes: got 2 and 3"):
        mcnemar_exact([1, 0], [1, 0, 0])


def test_single_experts_and_ablations_evaluate_the_hemidiff_checkpoint():
    sensors = ("rgb", "pointcloud", "tactile")
    assert trained_by("expert_rgb") == trained_by("no_router") == trained_by("hemidiff") == "hemidiff"
    assert trained_by("feature_concat") == "feature_concat" and trained_by("diffusion_blind") == "diffusion_blind"
    assert modalities_of("expert_rgb", sensors) == ("rgb",) and modalities_of("hemidiff", sensors) == sensors
    assert modalities_of("diffusion_blind", sensors) == ()
    assert eval_flags("expert_rgb", sensors) == [
        '--policy.disabled_modalities=["pointcloud", "tactile"]',
        "--policy.coordination_lambda=0",
    ]
    assert eval_flags("no_router", sensors) == ["--policy.router_mode=uniform"] and eval_flags("hemidiff", sensors) == []


def test_budget_projects_from_measured_rates(tmp_path):
    log = tmp_path / "train.log"
    log.write_text("step:10 loss:1.0 updt_s:0.500 data_s:0.100\nstep:20 loss:0.9 updt_s:0.300 data_s:0.050\n")
    assert budget.training_rate(log, wall=37.0, steps=20) == {"step_s": 0.35, "startup_s": 30.0}
    log.write_text("no step lines")
    with pytest.raises(RuntimeError, match="cannot measure seconds per step"):
        budget.training_rate(log, wall=1.0, steps=20)
    protocol = json.loads((ROOT / "benchmarks" / "protocols" / "cpu.json").read_text())
    rate = lambda: {"train": {m: {"step_s": 1.0, "startup_s": 0.0} for m in ("diffusion_blind", "diffusion", "hemidiff", "feature_concat")},
                    "eval": {m: {"episode_s": 1.0, "startup_s": 0.0} for m in ("diffusion_blind", "diffusion", "hemidiff", "feature_concat")},
                    "demo_s": 1.0}
    rows = budget.project(protocol, {t: rate() for t in protocol["tasks"]}, protocol["methods"], ["diffusion_blind", "diffusion"])
    by_stage = {r["stage"].split(" (")[0]: r for r in rows}
    grid = protocol["calibration"]["grid"]
    cal = by_stage["LiftTray-v0: calibration, whole grid"]
    assert cal["count"] == 2 * len(grid)
    assert cal["seconds"] == 2 * sum(s["steps"] + protocol["calibration"]["eval_episodes"] for s in grid)
    trainings = next(r for r in rows if r["stage"].startswith("LiftTray-v0: trainings"))
    assert trainings["count"] == 2 and trainings["seconds"] == 2 * max(s["steps"] for s in grid)  # hemidiff, concat
    evals = by_stage["LiftTray-v0: nominal evaluations, 50 episodes"]
    assert evals["count"] == len(protocol["methods"]) and evals["seconds"] == 50 * len(protocol["methods"])
    robustness = by_stage["LiftTray-v0: robustness, 50 episodes"]
    assert robustness["count"] == 3 * len(protocol["robustness"]["perturbations"])
    projection = {"protocol": "cpu", "machine": "test", "load": [], "rows": rows, "jobs": 2, "threads": 1,
                  "rates": {t: rate() for t in protocol["tasks"]}}
    total = sum(r["seconds"] for r in rows) / 3600
    assert f"| **total** | | **{total:.2f}** |" in budget.markdown(projection)
    assert f"| **wall time with `--jobs 2`** (the runs spread over 2 workers, each at the probed 1-thread rates) | | **{total / 2:.2f}** |" in budget.markdown(projection)
    assert "wall time with" not in budget.markdown({**projection, "jobs": 1})


def test_the_micro_protocol_samples_as_the_cpu_protocol_does():
    """The test-sized run exercises the cpu protocol's sampling: the clean chunk predicted, DDIM skipping timesteps."""
    protocols = {name: json.loads((ROOT / "benchmarks" / "protocols" / f"{name}.json").read_text()) for name in
                 ("cpu", "micro")}
    for policy in ("hemidiff", "diffusion"):
        cpu, micro = (json.loads((ROOT / protocols[name]["configs"][policy]).read_text())["policy"]
                      for name in ("cpu", "micro"))
        assert (micro["prediction_type"], micro["noise_scheduler_type"]) == (
            cpu["prediction_type"], cpu["noise_scheduler_type"]) == ("sample", "DDIM"), policy
        assert micro["num_inference_steps"] < micro["num_train_timesteps"], policy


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
    assert "| HemiDiff (full) | -6 (-11%) |" in report  # change from nominal, in points and relative
    good = _synthetic(
        {"expert_rgb": 0.4, "feature_concat": 0.4, "hemidiff": 0.6}, {"feature_concat": 0.1, "hemidiff": 0.5}
    )
    assert all(r["holds"] for r in targets(good)) and "falls short" not in markdown(good)


def test_report_tests_failed_modality_losses_and_heterogeneous_rows_on_the_same_seeds():
    results = _synthetic({"expert_rgb": 0.5, "feature_concat": 0.5, "hemidiff": 0.8}, {})
    task, seeds = results["tasks"][0], list(range(100000, 100010))
    row = lambda wins: {**summarize(wins), "per_episode": wins, "seeds": seeds, "stage_per_episode": [4 * w for w in wins]}
    nominal, perturbed = [True] * 8 + [False] * 2, [False] * 4 + [True] * 4 + [False] * 2
    results["cells"]["hemidiff"][task] = row(nominal)
    results["robustness"] = {"hemidiff": {task: {"modality_dropped": row(perturbed)}}}
    lost = failed_modality_paired(results)
    assert [(t["method"], t["a_only"], t["b_only"]) for t in lost] == [("hemidiff", 4, 0)]
    assert lost[0]["p_value"] == pytest.approx(0.125)  # 4 discordant, all one way: 2 * 0.5**4
    results["heterogeneous"] = {task: {"rgb_expert": row([True] * 6 + [False] * 4),
                                       "hemidiff_router": row([True] * 2 + [False] * 8),
                                       "feature_concat_paired": row([False] * 10)}}
    tests = heterogeneous_paired(results["heterogeneous"][task])
    assert [(t["row"], t["other"], t["a_only"], t["b_only"]) for t in tests] == [
        ("hemidiff_router", "rgb_expert", 0, 4), ("hemidiff_router", "feature_concat_paired", 2, 0)]
    verdicts = {r["target"]: r["holds"] for r in targets(results) if "heterogeneous" in r["target"]}
    assert list(verdicts.values()) == [False, True]  # below the RGB expert, above Feature Concat
    report = markdown(results)
    assert "| LiftTray-v0 | modality_dropped | HemiDiff (full) | 10 | 4 | 0 | 0.125 |" in report
    assert "heterogeneous data: HemiDiff (router trained on the paired demos) > RGB expert alone" in report


def test_report_pairs_hemidiff_with_the_best_single_expert_and_feature_concat_on_the_same_seeds():
    results = _synthetic({"expert_rgb": 0.2, "expert_tactile": 0.4, "feature_concat": 0.3, "hemidiff": 0.6}, {})
    task = results["tasks"][0]
    for cell in results["cells"].values():
        k = cell[task]["successes"]
        cell[task] |= {"per_episode": [True] * k + [False] * (50 - k), "seeds": list(range(50))}
    rows = {r["other"]: r for r in paired(results)}
    assert set(rows) == {"expert_tactile", "feature_concat"}
    assert rows["expert_tactile"] | {"p_value": None} == {
        "other": "expert_tactile", "tasks": task, "hemidiff": 0.6, "reference": 0.4, "n": 50,
        "a_only": 10, "b_only": 0, "p_value": None,
    }
    assert rows["expert_tactile"]["p_value"] == pytest.approx(2 / 2**10)
    assert "## Paired comparisons" in markdown(results)
    results["cells"]["feature_concat"][task]["seeds"] = list(range(1, 51))  # other seeds: not paired
    assert {r["other"] for r in paired(results)} == {"expert_tactile"}


def _run(work: Path, results: Path, capsys, *extra: str) -> str:
    """The runner in this process on the micro protocol (what it printed); `--jobs 1`, so no threads."""
    from benchmarks.reproduce.__main__ import main

    capsys.readouterr()
    main(["--micro", "--workdir", str(work), "--results", str(results), *extra])
    return capsys.readouterr().out


MAIN_STAGES = ("--stages", "main", "robustness", "diagnostics")
"""Everything but the heterogeneous stage, which `test_micro_heterogeneous_stage` runs beside it."""


@pytest.mark.slow
@pytest.mark.timeout(1860)  # above its CLI run's own limit
def test_micro_end_to_end_calibration_and_resume(tmp_path, capsys):
    work, out = tmp_path / "work", tmp_path / "results"
    # the first run goes through the GPU protocol's script, two trainings / evaluations at a time
    env = {**os.environ, "PROTOCOL": "micro", "JOBS": "2", "WORKDIR": str(work), "OUT": str(tmp_path),
           "TIMEOUT": "860"}  # run.sh's default (570 s, a device command's limit) is tight beside other tests
    done = subprocess.run(["bash", str(ROOT / "benchmarks" / "gpu" / "run.sh"), *MAIN_STAGES], cwd=ROOT, env=env,
                          check=False, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert (tmp_path / "gpu_card.txt").exists() and (tmp_path / "run.log").exists()
    (tmp_path / "reproduce_micro").rename(out)
    results = json.loads((out / "ledger.json").read_text())
    task = "LiftTray-v0"
    for method in ("diffusion", "hemidiff"):
        c = results["cells"][method][task]
        assert c["n"] == 1 and len(c["per_episode"]) == 1 and c["seeds"] == [100000]
        assert c["successes"] == sum(c["per_episode"]) and c["success_rate"] == c["successes"] / c["n"]
        assert c["ci95"] == list(wilson(c["successes"], c["n"]))
        assert c["setting"] == {"difficulty": "easy", "demos": 2, "steps": 2}
        assert (work / c["checkpoint"] / "model.safetensors").exists()
        trained = json.loads((work / c["checkpoint"] / "config.json").read_text())  # the cpu protocol's sampling
        assert (trained["prediction_type"], trained["noise_scheduler_type"]) == ("sample", "DDIM")
        dropped = results["robustness"][method][task]["modality_dropped"]
        assert dropped["n"] == 1 and "pointcloud" in dropped["env_modalities"]
    for rgb_policy in ("diffusion", "act", "vqbet"):  # LeRobot's own, trained offline (no backbone download)
        assert results["cells"][rgb_policy][task]["env_modalities"] == ["rgb"]
    assert results["cells"]["diffusion_blind"][task]["env_modalities"] == []
    # the single expert is the HemiDiff checkpoint with the other experts disabled, on an env that observes tactile
    expert = results["cells"]["expert_tactile"][task]
    assert expert["checkpoint"] == results["cells"]["hemidiff"][task]["checkpoint"]
    assert expert["env_modalities"] == ["tactile"] and expert["train_seconds"] is None
    diag = results["diagnostics"][task]["nominal"]
    assert diag["expert_names"] == ["rgb", "pointcloud", "semantic", "tactile"]
    for arm in ("left", "right"):
        assert sum(diag["router_weights_mean"][arm].values()) == pytest.approx(1.0, abs=1e-4)
        assert all(len(c[arm]) == 4 for c in diag["chunks"])
    pairs = [f"{a}|{b}" for i, a in enumerate(diag["expert_names"]) for b in diag["expert_names"][i + 1:]]
    assert list(diag["expert_cosine_mean"]) == pairs
    assert all(math.isfinite(v) and abs(v) < 1 - 1e-6 for v in diag["expert_cosine_mean"].values())  # they differ
    dropped = results["diagnostics"][task]["modality_dropped"]
    assert dropped["perturbation"] == "modality_dropped" and len(dropped["chunks"]) == len(diag["chunks"]) == 3
    # the dropped point cloud is masked: no router weight on it in any chunk
    assert all(c[arm][1] == 0 for c in dropped["chunks"] for arm in ("left", "right"))
    assert "heterogeneous" not in results  # a stage not asked for
    report = (out / "claims.md").read_text()
    dp = {0: "0% [0, 79]", 1: "100% [21, 100]"}[results["cells"]["diffusion"][task]["successes"]]  # Wilson, n=1
    assert f"| DP (LeRobot diffusion, RGB) | {dp} (n=1) |" in report
    # rows of the success table, the robustness table and its change from nominal
    assert sum(line.startswith("| HemiDiff (full) |") for line in report.splitlines()) == 3
    assert "## Targets" in report
    shared = schema.load(out)  # the shared-schema summary beside the ledger
    assert shared["suite"] == "reproduce/micro" and [s["name"] for s in shared["sections"]] == ["success"]
    assert shared["sections"][0]["provenance"]["git_commit"] and (out / "report.md").exists()
    for png in ("success.png", "robustness.png", "router_weights.png"):
        assert (out / png).stat().st_size > 1000

    # Calibration reuses the blind and RGB diffusion checkpoints of the same setting (two evaluations).
    trained = sorted((work / "train").rglob("model.safetensors"))
    stamps = [p.stat().st_mtime for p in trained]
    _run(work, out, capsys, "--calibrate")
    cal = json.loads((out / "calibration.json").read_text())
    run = cal["runs"][task]["easy_2demos_2steps"]
    assert run["setting"] == {"difficulty": "easy", "demos": 2, "steps": 2}
    assert run["diffusion"]["n"] == run["diffusion_blind"]["n"] == 1
    assert run["diffusion"]["train_seconds"] is None and run["diffusion_blind"]["train_seconds"] is None
    assert cal["chosen"][task]["key"] == "easy_2demos_2steps"
    blind_ok = run["diffusion_blind"]["success_rate"] <= 0.3
    assert cal["chosen"][task]["in_target"] is (blind_ok and 0.2 <= run["diffusion"]["success_rate"] <= 0.7)
    micro_batch = json.loads((ROOT / "configs" / "reproduce" / "micro" / "diffusion.json").read_text())["batch_size"]
    assert f"| LiftTray-v0 | easy | 2 | 2 x {micro_batch} |" in (out / "calibration.md").read_text()
    assert [p.stat().st_mtime for p in trained] == stamps
    assert {s["name"] for s in schema.load(out)["sections"]} == {"success", "calibration"}

    # The chosen setting feeds the main run, whose cells (same setting) stay done: dropping one robustness cell
    # reruns only that evaluation, not the training, and nothing else.
    del results["robustness"]["hemidiff"][task]["modality_dropped"]
    (out / "ledger.json").write_text(json.dumps(results))
    log = _run(work, out, capsys, *MAIN_STAGES)
    assert (
        "hemidiff / LiftTray-v0 done, skipped" in log and "reproduce: hemidiff / LiftTray-v0 / modality_dropped" in log
    )
    assert log.count("done, skipped") == 9  # 6 nominal cells, the other robustness cell, 2 diagnostics
    assert [p.stat().st_mtime for p in trained] == stamps
    rerun = json.loads((out / "ledger.json").read_text())
    assert rerun["cells"] == results["cells"] and rerun["settings"][task]["source"] == "calibration"
    assert rerun["robustness"]["hemidiff"][task]["modality_dropped"]["n"] == 1
    claims = (out / "claims.md").read_text()
    (out / "claims.md").unlink()
    _run(work, out, capsys, "--report-only")  # rebuilt from the files alone
    assert (out / "claims.md").read_text() == claims


@pytest.mark.slow
@pytest.mark.timeout(960)  # above its CLI run's own limit
def test_micro_heterogeneous_stage(tmp_path):
    """The heterogeneous-data rows alone: their datasets, trainings, compositions, evaluations and router traces."""
    work, out = tmp_path / "work", tmp_path / "results"
    cmd = [sys.executable, "-m", "benchmarks.reproduce", "--micro", "--stages", "heterogeneous", "--jobs", "2",
           "--workdir", str(work), "--results", str(out)]
    done = subprocess.run(cmd, cwd=ROOT, check=False, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    results = json.loads((out / "ledger.json").read_text())
    task = "LiftTray-v0"
    assert results["cells"] == {} and not (work / "data" / f"{task}_easy").exists()  # no main-table demos
    hetero = results["heterogeneous"][task]
    assert list(hetero) == ["rgb_expert", "hemidiff_router", "hemidiff_router_heldout", "hemidiff_fixed",
                            "feature_concat_paired"]
    for row in hetero.values():
        assert row["n"] == 1 and row["env_modalities"] == ["rgb", "tactile"] and len(row["stage_per_episode"]) == 1
    # the held-out router trains on other demos that carry the experts' (shared) statistics
    data = work / "data"
    assert json.loads((next(data.glob("hetero_heldout__*")) / "meta" / "stats.json").read_text()) == json.loads(
        (next(data.glob("hetero_paired__*")) / "meta" / "stats.json").read_text())
    routed = results["heterogeneous_router"][task]
    assert list(routed) == ["hemidiff_router", "hemidiff_router_heldout"]
    for trace in routed.values():
        assert trace["expert_names"] == ["rgb", "tactile"]
        assert sum(trace["router_weights_mean"]["left"].values()) == pytest.approx(1.0, abs=1e-4)
    report = (out / "claims.md").read_text()
    assert "## Heterogeneous data on LiftTray-v0" in report and "| HemiDiff: the same experts, fixed equal weights |" in report
