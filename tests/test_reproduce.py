"""benchmarks.reproduce: Wilson intervals, target verdicts, the oracle and retrained-router rows and the cells' provenance in
the report, and an end-to-end micro run (slow)."""

from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path

import bounded
import pytest

ROOT = Path(__file__).resolve().parents[1]

from benchmarks import schema
from benchmarks.reproduce import budget, cells, records
from benchmarks.reproduce.methods import SAME_KIND_CORRUPTIONS, eval_flags, modalities_of, same_kind_corruptions, trained_by
from benchmarks.reproduce.report import (ORACLE, cell_records, failed_modality_paired, heterogeneous_paired, markdown,
                                         oracle, paired, targets)
from benchmarks.reproduce.stats import mcnemar_exact, summarize, wilson


def test_a_cli_run_is_forked_with_the_callers_directory_and_reports_its_exit_status(tmp_path, monkeypatch):
    """`cells.run` runs `python -m <module>` forked from the pre-imported server: in the caller's working directory
    (a relative path resolves there), output in the log, a failure raised with the log's tail."""
    monkeypatch.chdir(tmp_path)
    Path("good.json").write_text('{"b": 1, "a": [2]}')
    Path("bad.json").write_text("{not json")
    log = tmp_path / "logs" / "good.log"
    assert cells.run([sys.executable, "-m", "json.tool", "--sort-keys", "good.json"], log) > 0
    assert log.read_text().splitlines()[0].startswith(f"$ {sys.executable} -m json.tool")
    assert json.loads(log.read_text().split("\n", 1)[1]) == {"a": [2], "b": 1}
    with pytest.raises(RuntimeError, match=r"json.tool failed \(1\); see .*bad.log:\n(.|\n)*Expecting property name"):
        cells.run([sys.executable, "-m", "json.tool", "bad.json"], tmp_path / "logs" / "bad.log")
    with pytest.raises(ValueError, match="the runner's CLIs run as"):
        cells.run(["lerobot-train", "--help"], log)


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
    assert robustness["count"] == len(protocol["robustness"]["methods"]) * len(protocol["robustness"]["perturbations"])
    assert {"expert_rgb", "expert_pointcloud", "expert_tactile", "hemidiff_robust"} <= set(protocol["robustness"]["methods"])
    router = by_stage[f"LiftTray-v0: router retrainings ['hemidiff_robust'] at {protocol['router_retraining']['steps']} steps"]
    assert router["count"] == 1 and router["seconds"] == protocol["router_retraining"]["steps"]  # at hemidiff's rate
    assert budget.probed(protocol, protocol["methods"], ["diffusion_blind", "diffusion"]) == [
        "diffusion_blind", "diffusion", "hemidiff", "feature_concat"]  # not hemidiff_robust: at hemidiff's rates
    assert "feature_concat" in budget.probed(protocol, ["hemidiff"], [])  # the heterogeneous stage trains one
    diagnostics = by_stage["diagnostics: one episode per task and case of ['hemidiff', 'hemidiff_robust']"]
    assert diagnostics["count"] == diagnostics["seconds"] == 2 * (1 + len(protocol["robustness"]["perturbations"]))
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
    outcomes = lambda r: [True] * round(50 * r) + [False] * (50 - round(50 * r))
    cell = lambda r: {**summarize(outcomes(r)), "per_episode": outcomes(r), "seeds": list(range(100000, 100050))}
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
    good = _synthetic(  # + 16 points over diffusion (8 episodes only HemiDiff solved: p = 0.008), experts at parity
        {"diffusion": 0.44, "expert_rgb": 0.4, "expert_pointcloud": 0.36, "feature_concat": 0.4, "hemidiff": 0.6},
        {"feature_concat": 0.1, "hemidiff": 0.5},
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


def _outcomes(results: dict, method: str, task: str, wins: list[bool], perturbation: str | None = None) -> None:
    """Set `method`'s cell on `task` (nominal, or under `perturbation`) to these per-episode outcomes."""
    table = results["cells"] if perturbation is None else results.setdefault("robustness", {})
    cell = {**summarize(wins), "per_episode": wins, "seeds": list(range(100000, 100000 + len(wins)))}
    if perturbation is None:
        table.setdefault(method, {})[task] = cell
    else:
        table.setdefault(method, {}).setdefault(task, {})[perturbation] = cell


def test_oracle_router_succeeds_on_a_seed_where_any_single_expert_does():
    results = _synthetic({"hemidiff": 0.5}, {})
    task = results["tasks"][0]
    results["protocol_settings"]["robustness"]["methods"] = ["expert_rgb", "expert_tactile", "hemidiff"]
    _outcomes(results, "expert_rgb", task, [True, False, False, False], "modality_dropped")
    assert oracle(results, task, "modality_dropped") is None  # the tactile expert's cell is missing
    _outcomes(results, "expert_tactile", task, [False, False, True, False], "modality_dropped")
    best = oracle(results, task, "modality_dropped")
    assert best["per_episode"] == [True, False, True, False] and best["success_rate"] == 0.5
    assert best["experts"] == ["expert_rgb", "expert_tactile"]
    assert f"| {ORACLE} | — | 50% [15, 85] (n=4) |" in markdown(results)  # no nominal expert cells: "—"
    results["robustness"]["expert_tactile"][task]["modality_dropped"]["seeds"] = [1, 2, 3, 4]
    assert oracle(results, task, "modality_dropped") is None  # other seeds: not paired


def test_report_pools_hemidiff_against_lerobot_diffusion_and_checks_the_issue_targets():
    results = _synthetic({}, {})
    protocol = results["protocol_settings"]
    protocol["tasks"] = results["tasks"] = ["LiftTray-v0", "Handover-v0"]
    protocol["robustness"]["tasks"] = ["LiftTray-v0"]
    results["settings"]["Handover-v0"] = results["settings"]["LiftTray-v0"]
    protocol["robustness"]["perturbations"]["occlusion"] = {"occlusion_patch": {"camera": "top", "size": 0.3}}
    win = lambda k, n=10: [True] * k + [False] * (n - k)
    for task in results["tasks"]:  # per task HemiDiff 8/10, diffusion 5/10, RGB expert 2/10, point cloud 4/10
        for method, k in (("hemidiff", 8), ("diffusion", 5), ("expert_rgb", 2), ("expert_pointcloud", 4)):
            _outcomes(results, method, task, win(k))
    results["methods"] = ["diffusion", "expert_rgb", "expert_pointcloud", "hemidiff"]
    rows = [r for r in paired(results) if r["other"] == "diffusion"]
    assert [(r["tasks"], r["a_only"], r["b_only"], r["n"]) for r in rows] == [
        ("LiftTray-v0", 3, 0, 10), ("Handover-v0", 3, 0, 10), ("all tasks", 6, 0, 20)]
    assert rows[-1]["p_value"] == pytest.approx(2 / 2**6)
    _outcomes(results, "hemidiff", "LiftTray-v0", win(6), "occlusion")  # drops 20 points
    _outcomes(results, "diffusion", "LiftTray-v0", win(1), "occlusion")  # drops 40
    verdicts = {r["target"]: (r["holds"], r["test"]) for r in targets(results)}
    over = "Nominal, pooled over the tasks: HemiDiff >= LeRobot diffusion-RGB + 10 points with p < 0.05"
    assert verdicts[over] == (True, "McNemar: 6 vs 0 of 20, p = 0.0312")
    rgb = ("Nominal, pooled over the tasks: single expert: rgb (DP analog) within 6 points of LeRobot diffusion-RGB "
           "(or p > 0.2)")
    assert verdicts[rgb] == (False, "McNemar: 0 vs 6 of 20, p = 0.0312")  # 30 points below, p < 0.2
    cloud = rgb.replace("rgb", "pointcloud").replace("6 points", "10 points")
    assert verdicts[cloud] == (True, "McNemar: 0 vs 2 of 20, p = 0.5")  # 10 points below: within
    assert verdicts["LiftTray-v0, occlusion: HemiDiff >= 60%"] == (True, "Wilson 95% [31, 83]")
    drop = "LiftTray-v0, occlusion: HemiDiff's drop from nominal <= half of LeRobot diffusion-RGB's"
    assert verdicts[drop] == (True, "McNemar: 5 vs 0 of 10, p = 0.0625")
    _outcomes(results, "hemidiff", "LiftTray-v0", win(5), "occlusion")  # drops 30 > 40 / 2
    assert {r["target"]: r["holds"] for r in targets(results)}[drop] is False
    assert f"| {drop} | 30.0 | 40.0 | McNemar: 4 vs 0 of 10, p = 0.125 | **NO** |" in markdown(results)
    del results["cells"]["diffusion"]["Handover-v0"]  # not every task: not measured
    assert {r["target"]: r["holds"] for r in targets(results)}[over] is None


def test_report_names_every_training_corruption_and_the_perturbations_no_training_saw():
    from gym_bimanual.perturbations import KINDS

    from lerobot_hemidiff.corruptions import CORRUPTIONS

    assert set(SAME_KIND_CORRUPTIONS) == set(KINDS)
    assert {c for same in SAME_KIND_CORRUPTIONS.values() for c in same} <= set(CORRUPTIONS)
    results = _synthetic({"hemidiff": 0.5, "hemidiff_robust": 0.5}, {})
    results["protocol_settings"] = json.loads((ROOT / "benchmarks" / "protocols" / "cpu.json").read_text())
    corruptions = results["protocol_settings"]["router_retraining"]["corruptions"]
    assert set(corruptions) <= set(CORRUPTIONS)
    report = markdown(results)
    assert "## HemiDiff, router retrained on corrupted observations" in report
    assert ", ".join(f"`{c}`" for c in corruptions) + "." in report
    assert "| occlusion | `occlusion_patch` | `rgb_coarse_dropout` |" in report
    assert "| push | `push` | none: no training saw this kind |" in report
    assert "| modality_dropped | `drop_modality` | none: no training saw this kind |" in report
    assert same_kind_corruptions({"lighting": {}}, ["rgb_gamma", "rgb_noise"]) == ["rgb_gamma"]
    with pytest.raises(ValueError, match=r"kinds \['smoke'\] are not in methods.SAME_KIND_CORRUPTIONS"):
        same_kind_corruptions({"smoke": {}}, corruptions)


def test_the_robustness_docs_table_is_methods_same_kind_corruptions():
    text = (ROOT / "docs" / "robustness.md").read_text()
    header = "| env perturbation | what it does | training corruptions of the same kind | how they differ |"
    rows = text.split(header + "\n|---|---|---|---|\n", 1)[1].split("\n\n", 1)[0].splitlines()
    cells = [[c.strip() for c in row.strip("|").split(" | ")] for row in rows]
    tabled = {kind.strip("`"): () if same == "none" else tuple(c.strip("`") for c in same.split(", "))
              for kind, _, same, _ in cells}
    assert list(tabled.items()) == list(SAME_KIND_CORRUPTIONS.items())


def test_router_weights_under_each_perturbation_are_tabled():
    results = _synthetic({"hemidiff": 0.5}, {})
    weights = {"left": {"rgb": 0.7, "tactile": 0.3}, "right": {"rgb": 0.4, "tactile": 0.6}}
    results["diagnostics"] = {"LiftTray-v0": {case: {"success": False, "router_weights_mean": weights,
                                                     "expert_cosine_mean": {"rgb|tactile": 0.5}}
                                              for case in ("nominal", "modality_dropped")}}
    results["diagnostics_retrained"] = {"LiftTray-v0": {"modality_dropped": {
        "success": True, "router_weights_mean": {arm: {"rgb": 1.0, "tactile": 0.0} for arm in ("left", "right")}}}}
    report = markdown(results).splitlines()
    assert "## Router weights under each perturbation" in report
    assert ("| HemiDiff (full) | LiftTray-v0 | modality_dropped | False | rgb 0.70, tactile 0.30 | rgb 0.40, "
            "tactile 0.60 |") in report
    assert ("| HemiDiff, router retrained on corrupted observations | LiftTray-v0 | modality_dropped | True | "
            "rgb 1.00, tactile 0.00 | rgb 1.00, tactile 0.00 |") in report


def test_a_cell_records_its_evaluation_and_the_training_of_its_checkpoint(tmp_path):
    training = records.Span().finish(log="logs/train.log")
    assert set(training) == {"git_commit", "git_dirty", "started_at", "finished_at", "seconds", "load_average_before",
                             "load_average_after", "log"}
    assert training["git_commit"] == records.CODE["git_commit"] and len(training["load_average_after"]) == 3
    assert records.read_training(tmp_path) is None  # trained before checkpoints kept a record
    records.write_training(tmp_path, training)
    cell = records.cell(tmp_path, records.Span())
    assert cell["training"] == training and cell["evaluation"]["started_at"] <= cell["evaluation"]["finished_at"]
    results = _synthetic({"hemidiff": 0.5, "expert_rgb": 0.5}, {"hemidiff": 0.5})
    results["cells"]["hemidiff"]["LiftTray-v0"]["provenance"] = cell
    results["robustness"]["hemidiff"]["LiftTray-v0"]["modality_dropped"]["provenance"] = {**cell, "training": None}
    assert [path for path, record in cell_records(results) if record] == [
        "cells / hemidiff / LiftTray-v0", "robustness / hemidiff / LiftTray-v0 / modality_dropped"]
    report = markdown(results)
    commit = records.CODE["git_commit"] or "outside git"
    assert f"| {commit} | 2 | {cell['evaluation']['started_at']} to {cell['evaluation']['started_at']} | 1 |" in report
    assert "Without a record: 1 cells (evaluated before cells kept one), 1 checkpoints" in report


def test_the_retrained_router_starts_from_the_hemidiff_checkpoint_with_the_protocols_corruptions(tmp_path, monkeypatch):
    protocol = json.loads((ROOT / "benchmarks" / "protocols" / "cpu.json").read_text())
    setting = {"difficulty": "easy", "demos": 3, "steps": 1500}
    runs = []
    monkeypatch.setattr(cells, "demos", lambda work, protocol, task, difficulty, n: tmp_path / "data")
    monkeypatch.setattr(cells, "lerobot_train", lambda work, protocol, out, steps, flags, data: runs.append(
        (out.name, steps, flags)) or (cells.final_checkpoint(out, steps), 1.0))
    checkpoint, _ = cells.train(tmp_path, protocol, "hemidiff_robust", "LiftTray-v0", setting)
    (base, base_steps, _), (robust, steps, flags) = runs
    assert base.startswith("hemidiff__") and base_steps == 1500 and robust.startswith("hemidiff_robust__")
    assert steps == protocol["router_retraining"]["steps"] and checkpoint.parent.name == f"{steps:06d}"
    hemidiff = cells.final_checkpoint(tmp_path / "train" / base, 1500)
    assert flags[:3] == [f"--policy.path={hemidiff}", "--policy.train_router_only=true",
                         f"--policy.router_corruptions={json.dumps(protocol['router_retraining']['corruptions'])}"]
    assert "--batch_size=32" in flags and flags[-1] == "--dataset.episodes=[0,1,2]"
    assert not cells.trained(tmp_path, protocol, "hemidiff_robust", "LiftTray-v0", setting)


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
    done = bounded.run(["bash", str(ROOT / "benchmarks" / "gpu" / "run.sh"), *MAIN_STAGES], cwd=ROOT, env=env,
                       timeout=900)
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
    expert, hemidiff = results["cells"]["expert_tactile"][task], results["cells"]["hemidiff"][task]
    assert expert["checkpoint"] == hemidiff["checkpoint"]
    assert expert["env_modalities"] == ["tactile"] and expert["train_seconds"] is None
    # every cell records its evaluation and the training of its checkpoint (reused checkpoints: the same record)
    commit = schema.load(out)["sections"][0]["provenance"]["git_commit"]
    for path, record in cell_records(results):
        assert record["evaluation"]["git_commit"] == commit and record["training"]["git_commit"] == commit, path
        assert record["evaluation"]["started_at"] <= record["evaluation"]["finished_at"], path
        assert len(record["evaluation"]["load_average_before"]) == 3, path
    assert expert["provenance"]["training"] == hemidiff["provenance"]["training"]
    assert results["diagnostics"][task]["nominal"]["provenance"]["training"] == hemidiff["provenance"]["training"]
    # the retrained router: 2 router-only steps from the HemiDiff checkpoint, on the protocol's corruptions
    robust = results["cells"]["hemidiff_robust"][task]
    assert robust["checkpoint"].endswith("000002/pretrained_model") and robust["checkpoint"] != hemidiff["checkpoint"]
    assert robust["provenance"]["training"] != hemidiff["provenance"]["training"]
    robust_config = json.loads((work / robust["checkpoint"] / "train_config.json").read_text())
    assert robust_config["policy"]["train_router_only"] is True
    assert robust_config["policy"]["router_corruptions"] == ["rgb_gamma", "pointcloud_dropout", "tactile_dead_pad"]
    assert robust_config["policy"]["pretrained_path"] == str(work / hemidiff["checkpoint"])
    for method in ("expert_tactile", "hemidiff_robust"):  # the robustness rows of a single expert and the new router
        assert results["robustness"][method][task]["modality_dropped"]["seeds"] == [100000]
    retrained = results["diagnostics_retrained"][task]  # its router traced as HemiDiff's is, nominal and perturbed
    assert list(retrained) == ["nominal", "modality_dropped"]
    assert retrained["nominal"]["provenance"]["training"] == robust["provenance"]["training"]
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
    # rows of the success table, the robustness table, its change from nominal and the 2 router traces
    assert sum(line.startswith("| HemiDiff (full) |") for line in report.splitlines()) == 5
    assert "## Targets" in report and "## Router weights under each perturbation" in report
    assert f"| {ORACLE} | " in report and "| modality_dropped | `drop_modality` | none: no training saw this kind |" in report
    assert f"| {commit} | {len(cell_records(results))} | " in report  # provenance: every cell at this commit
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
    assert run["diffusion"]["provenance"]["training"] == results["cells"]["diffusion"][task]["provenance"]["training"]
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
    assert log.count("done, skipped") == 14  # 7 nominal cells, the 3 other robustness cells, 2 x 2 router traces
    assert [p.stat().st_mtime for p in trained] == stamps
    rerun = json.loads((out / "ledger.json").read_text())
    assert rerun["cells"] == results["cells"] and rerun["settings"][task]["source"] == "calibration"
    assert rerun["robustness"]["hemidiff"][task]["modality_dropped"]["n"] == 1
    claims = (out / "claims.md").read_text()
    (out / "claims.md").unlink()
    _run(work, out, capsys, "--report-only")  # rebuilt from the files alone
    assert (out / "claims.md").read_text() == claims


@pytest.mark.slow
@pytest.mark.timeout(540)  # above its CLI run's own limit
def test_micro_heterogeneous_stage(tmp_path):
    """The heterogeneous-data rows alone: their datasets, trainings, compositions, evaluations and router traces."""
    work, out = tmp_path / "work", tmp_path / "results"
    cmd = [sys.executable, "-m", "benchmarks.reproduce", "--micro", "--stages", "heterogeneous", "--jobs", "2",
           "--workdir", str(work), "--results", str(out)]
    done = bounded.run(cmd, cwd=ROOT, timeout=480)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    results = json.loads((out / "ledger.json").read_text())
    task = "LiftTray-v0"
    assert results["cells"] == {} and not (work / "data" / f"{task}_easy").exists()  # no main-table demos
    hetero = results["heterogeneous"][task]
    assert list(hetero) == ["rgb_expert", "hemidiff_router", "hemidiff_router_heldout", "hemidiff_fixed",
                            "feature_concat_paired"]
    for row in hetero.values():
        assert row["n"] == 1 and row["env_modalities"] == ["rgb", "tactile"] and len(row["stage_per_episode"]) == 1
        assert row["provenance"]["evaluation"]["git_commit"] == row["provenance"]["training"]["git_commit"]
    assert hetero["hemidiff_fixed"]["provenance"]["training"]["log"].startswith("logs/compose_composed_fixed__")
    assert hetero["hemidiff_router"]["provenance"]["training"]["log"].startswith("logs/train_hetero_router__")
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
