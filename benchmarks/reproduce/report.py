"""The Markdown report, generated from the results JSON only: success tables, robustness, targets, diagnostics."""

from __future__ import annotations

import json

from .heterogeneous import COMPOSED as HETEROGENEOUS_COMPOSED, REFERENCES as HETEROGENEOUS_REFERENCES
from .heterogeneous import ROUTED as HETEROGENEOUS_ROUTED, ROWS as HETEROGENEOUS_ROWS
from .methods import METHODS, SINGLE_EXPERTS
from .stats import mcnemar_exact

TARGETS = {"over_best_single_expert": 0.10, "over_feature_concat": 0.08, "failed_modality_loss_ratio": 0.5}
"""HemiDiff full >= best single expert + 10 points and >= Feature Concat + 8; under a failed modality it loses at
most half of what Feature Concat loses."""


def _cell(c: dict | None) -> str:
    if not c:
        return "—"
    low, high = c["ci95"]
    return f"{100 * c['success_rate']:.0f}% [{100 * low:.0f}, {100 * high:.0f}] (n={c['n']})"


def mean_success(results: dict, method: str) -> float | None:
    """Mean success rate of a method over the protocol's tasks (None unless every task has a result)."""
    cells = results["cells"].get(method, {})
    rates = [cells[t]["success_rate"] for t in results["tasks"] if t in cells]
    return sum(rates) / len(rates) if rates and len(rates) == len(results["tasks"]) else None


def _failed_modality_cells(results: dict) -> dict[tuple[str, str], dict[str, tuple[dict, dict]]]:
    """(task, failed-modality perturbation) -> method -> (nominal cell, perturbed cell), for HemiDiff and Feature
    Concat where both cells exist."""
    rob, settings = results.get("robustness", {}), results["protocol_settings"]["robustness"]
    out = {}
    for pert in settings["failed_modality"]:
        for task in settings["tasks"]:
            pairs = {m: (results["cells"].get(m, {}).get(task), rob.get(m, {}).get(task, {}).get(pert))
                     for m in ("hemidiff", "feature_concat")}
            out[(task, pert)] = {m: pair for m, pair in pairs.items() if all(pair)}
    return out


def targets(results: dict) -> list[dict]:
    """Each paper-claim target: what it compares, the measured values and whether it holds (None: not measured)."""
    hemi = mean_success(results, "hemidiff")
    best = best_single_expert(results)
    singles = {best: mean_success(results, best)} if best else {}
    concat = mean_success(results, "feature_concat")
    rows = [
        {
            "target": f"HemiDiff >= best single expert ({best or 'none run'}) + 10 points",
            "hemidiff": hemi,
            "reference": singles.get(best),
            "holds": None
            if hemi is None or best is None
            else hemi >= singles[best] + TARGETS["over_best_single_expert"],
        },
        {
            "target": "HemiDiff >= Feature Concat + 8 points",
            "hemidiff": hemi,
            "reference": concat,
            "holds": None if hemi is None or concat is None else hemi >= concat + TARGETS["over_feature_concat"],
        },
    ]
    for (task, pert), pairs in _failed_modality_cells(results).items():
        loss = {m: nominal["success_rate"] - perturbed["success_rate"] for m, (nominal, perturbed) in pairs.items()}
        holds = None
        if len(loss) == 2:
            holds = loss["hemidiff"] <= TARGETS["failed_modality_loss_ratio"] * max(loss["feature_concat"], 0.0)
        rows.append(
            {
                "target": f"{task}, {pert}: HemiDiff loss <= half of Feature Concat's loss",
                "hemidiff": loss.get("hemidiff"),
                "reference": loss.get("feature_concat"),
                "holds": holds,
            }
        )
    for task, het in results.get("heterogeneous", {}).items():
        composed = het.get(HETEROGENEOUS_ROUTED[0])
        for other in HETEROGENEOUS_REFERENCES:
            reference = het.get(other)
            rows.append(
                {
                    "target": f"{task}, heterogeneous data: HemiDiff (router trained on the paired demos) > "
                    f"{HETEROGENEOUS_ROWS[other]}",
                    "hemidiff": composed["success_rate"] if composed else None,
                    "reference": reference["success_rate"] if reference else None,
                    "holds": None if not composed or not reference else composed["success_rate"] > reference["success_rate"],
                }
            )
    return rows


def best_single_expert(results: dict) -> str | None:
    """The single-expert row with the highest mean success over the tasks (None if none has every task)."""
    singles = {m: mean_success(results, m) for m in SINGLE_EXPERTS if mean_success(results, m) is not None}
    return max(singles, key=singles.get) if singles else None


def paired(results: dict) -> list[dict]:
    """HemiDiff against the best single expert and against Feature Concat on the same seeds: per task and pooled
    over the tasks, the episodes only HemiDiff solved, only the other solved, and the exact McNemar p-value."""
    rows = []
    hemi = results["cells"].get("hemidiff", {})
    for other in (best_single_expert(results), "feature_concat"):
        cells = results["cells"].get(other, {}) if other else {}
        tasks = [t for t in results["tasks"] if t in hemi and t in cells and hemi[t].get("seeds") == cells[t].get("seeds")]
        tasks = [t for t in tasks if hemi[t].get("seeds")]
        groups = [(t, [t]) for t in tasks] + ([("all tasks", tasks)] if len(tasks) > 1 else [])
        for label, group in groups:
            a = [x for t in group for x in hemi[t]["per_episode"]]
            b = [x for t in group for x in cells[t]["per_episode"]]
            rows.append({"other": other, "tasks": label, "hemidiff": sum(a) / len(a), "reference": sum(b) / len(b),
                         "n": len(a), **mcnemar_exact(a, b)})
    return rows


def heterogeneous_paired(rows: dict) -> list[dict]:
    """Each composed row of the heterogeneous table against the RGB expert alone and against Feature Concat on the
    paired demos, on the same seeds: the episodes only the composition solved, only the other, exact McNemar p."""
    out = []
    for name in HETEROGENEOUS_COMPOSED:
        for other in HETEROGENEOUS_REFERENCES:
            a, b = rows.get(name), rows.get(other)
            if a and b and a.get("seeds") and a["seeds"] == b.get("seeds"):
                out.append({"row": name, "other": other, "n": a["n"],
                            **mcnemar_exact(a["per_episode"], b["per_episode"])})
    return out


def failed_modality_paired(results: dict) -> list[dict]:
    """Per failed-modality perturbation and method, nominal against perturbed on the same seeds: the episodes lost,
    those gained, and the exact McNemar p (is the loss more than noise?)."""
    out = []
    for (task, pert), pairs in _failed_modality_cells(results).items():
        for m, (nominal, perturbed) in pairs.items():
            if nominal.get("seeds") and nominal["seeds"] == perturbed.get("seeds"):
                test = mcnemar_exact(nominal["per_episode"], perturbed["per_episode"])
                out.append({"task": task, "perturbation": pert, "method": m, "n": nominal["n"], **test})
    return out


def _drop(nominal: dict | None, perturbed: dict | None) -> str:
    """Perturbed minus nominal success in points, and relative to nominal ("—" where either is missing)."""
    if not nominal or not perturbed:
        return "—"
    a, b = nominal["success_rate"], perturbed["success_rate"]
    relative = f" ({100 * (b - a) / a:+.0f}%)" if a > 0 else ""
    return f"{100 * (b - a):+.0f}{relative}"


def _pct(x: float | None) -> str:
    return "—" if x is None else f"{100 * x:.1f}"


def markdown(results: dict) -> str:
    """The whole report."""
    tasks, p = results["tasks"], results["protocol_settings"]
    out = [
        f"# Paper-claims benchmark: `{results['protocol']}` protocol",
        "",
        p["description"],
        "",
        (
            f"Machine: {results['machine']}. Generated from `results.json` by `python -m benchmarks.reproduce`; every number "
            "comes from a run recorded there. Cells: success rate [95% Wilson interval] (evaluation episodes), fixed "
            f"seeds {p['eval']['seed']} + k."
        ),
        "",
        "## Training settings per task",
        "",
        "| task | difficulty | demos | training steps | source |",
        "|---|---|---|---|---|",
    ]
    for t in tasks:
        s = results["settings"][t]
        out.append(f"| {t} | {s['difficulty']} | {s['demos']} | {s['steps']} | {s['source']} |")
    out += [
        "",
        "## Success per task (Tables II/IV analog)",
        "",
        "| method | " + " | ".join(tasks) + " | mean (%) |",
        "|---|" + "---|" * (len(tasks) + 1),
    ]
    for name in results["methods"]:
        row = results["cells"].get(name, {})
        out.append(
            f"| {METHODS[name].label} | "
            + " | ".join(_cell(row.get(t)) for t in tasks)
            + f" | {_pct(mean_success(results, name))} |"
        )
    rob = results.get("robustness", {})
    perts = list(p["robustness"]["perturbations"])
    for task in p["robustness"]["tasks"]:
        cells, changes = [], []
        for m in (m for m in p["robustness"]["methods"] if m in results["methods"]):
            nominal, by_pert = results["cells"].get(m, {}).get(task), rob.get(m, {}).get(task, {})
            cells.append(f"| {METHODS[m].label} | {_cell(nominal)} | "
                         + " | ".join(_cell(by_pert.get(x)) for x in perts) + " |")
            changes.append(f"| {METHODS[m].label} | " + " | ".join(_drop(nominal, by_pert.get(x)) for x in perts) + " |")
        out += [
            "",
            f"## Robustness on {task} (Fig. 11(a) analog; eval-only reruns of the same checkpoints)",
            "",
            "| method | nominal | " + " | ".join(perts) + " |",
            "|---|---|" + "---|" * len(perts),
            *cells,
            "",
            f"Change from nominal on {task}, in points of success (relative change in parentheses):",
            "",
            "| method | " + " | ".join(perts) + " |",
            "|---|" + "---|" * len(perts),
            *changes,
        ]
    for task, rows in results.get("heterogeneous", {}).items():
        if not rows:  # its rows are still running
            continue
        top = max(max(r["stage_per_episode"], default=0) for r in rows.values())
        out += [
            "",
            f"## Heterogeneous data on {task} (Section IV-D analog)",
            "",
            (
                f"RGB expert on the task's demos recorded with RGB only; tactile expert, router and Feature Concat on "
                f"1/{p['heterogeneous']['paired_ratio']} as many other demos recorded with RGB and tactile (the paired "
                "demos); the held-out router on as many paired demos again, which neither expert was trained on. Stage "
                "columns: share of episodes that reached at least that stage (the last is success). Router weight: "
                "the trained router's mean weight on the tactile expert over one episode from the diagnostics seed."
            ),
            "",
            "| policy | success [95% CI] | " + " | ".join(f"stage >= {k}" for k in range(1, top + 1))
            + " | router weight on tactile, left / right (one episode) |",
            "|---|---|" + "---|" * top + "---|",
        ]
        routed = results.get("heterogeneous_router", {}).get(task, {})
        for name, r in rows.items():
            reach = [sum(x >= k for x in r["stage_per_episode"]) / r["n"] for k in range(1, top + 1)]
            weights = routed[name]["router_weights_mean"] if name in routed else None
            tactile = f"{weights['left']['tactile']:.2f} / {weights['right']['tactile']:.2f}" if weights else ""
            out.append(
                f"| {HETEROGENEOUS_ROWS[name]} | {_cell(r)} | " + " | ".join(f"{100 * x:.0f}%" for x in reach)
                + f" | {tactile} |"
            )
        tests = heterogeneous_paired(rows)
        if tests:
            out += ["", "Paired on the same seeds (exact McNemar):", "",
                    "| composed | vs | episodes | only composed | only other | p |", "|---|---|---|---|---|---|"]
            out += [f"| {HETEROGENEOUS_ROWS[t['row']]} | {HETEROGENEOUS_ROWS[t['other']]} | {t['n']} | {t['a_only']} | "
                    f"{t['b_only']} | {t['p_value']:.3g} |" for t in tests]
    pairs = paired(results)
    if pairs:
        out += [
            "",
            "## Paired comparisons (same seeds, exact McNemar test)",
            "",
            "| HemiDiff vs | tasks | HemiDiff (%) | other (%) | episodes | only HemiDiff | only other | p |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for r in pairs:
            out.append(
                f"| {METHODS[r['other']].label} | {r['tasks']} | {_pct(r['hemidiff'])} | {_pct(r['reference'])} | "
                f"{r['n']} | {r['a_only']} | {r['b_only']} | {r['p_value']:.3g} |"
            )
    rows = targets(results)
    out += ["", "## Targets", "", "| target | HemiDiff | reference | holds |", "|---|---|---|---|"]
    for r in rows:
        verdict = {True: "yes", False: "**NO**", None: "not measured"}[r["holds"]]
        out.append(f"| {r['target']} | {_pct(r['hemidiff'])} | {_pct(r['reference'])} | {verdict} |")
    missed = [r["target"] for r in rows if r["holds"] is not True]
    if missed:
        out += [
            "",
            "## Where HemiDiff falls short (diagnostics, no tuning)",
            "",
            "These targets are not met (or not measured): " + "; ".join(missed) + ".",
            "",
            "Nominal against each failed modality on the same seeds (exact McNemar; lost: solved nominally only):",
            "",
            "| task | perturbation | method | episodes | lost | gained | p |",
            "|---|---|---|---|---|---|---|",
            *(f"| {t['task']} | {t['perturbation']} | {METHODS[t['method']].label} | {t['n']} | {t['a_only']} | "
              f"{t['b_only']} | {t['p_value']:.3g} |" for t in failed_modality_paired(results)),
            "",
            (
                "Training length and data per task are in the settings table above. Router weights: mean per arm "
                "over one episode of the HemiDiff checkpoint (a seed outside the evaluation seeds); cosine: mean "
                "pairwise cosine similarity of the experts' predictions along each chunk's reverse diffusion, "
                "averaged over the episode's chunks (near 1: the experts agree and composition adds little)."
            ),
            "",
            "| task | case | episode success | router weights left | router weights right | expert cosine |",
            "|---|---|---|---|---|---|",
        ]
        traced = [(task, case, d) for task, cases in results.get("diagnostics", {}).items() for case, d in cases.items()]
        traced += [(task, f"heterogeneous: {row}", d)  # the composed RGB + tactile checkpoints' trained routers
                   for task, rows in results.get("heterogeneous_router", {}).items() for row, d in rows.items()]
        for task, case, d in traced:
            fmt = lambda w: ", ".join(f"{k.replace('|', '/')} {v:.2f}" for k, v in w.items())  # a|b: a pair
            out.append(
                f"| {task} | {case} | {d['success']} | {fmt(d['router_weights_mean']['left'])} | "
                f"{fmt(d['router_weights_mean']['right'])} | {fmt(d['expert_cosine_mean'])} |"
            )
    out += [
        "",
        "## Plots",
        "",
        "- `success.png`: success per task and method with 95% intervals",
        "- `robustness.png`: success under each perturbation",
        (f"- `router_weights.png`: per-arm router weights over one episode of {p['diagnostics']['router_plot_task']}"),
        "",
    ]
    return "\n".join(out)


def calibration_markdown(calibration: dict) -> str:
    """The calibration runs (LeRobot diffusion blind and with RGB, per task and setting) and the setting chosen."""
    low, high = calibration["target"]
    blind, rgb = calibration["methods"]
    out = [
        f"# Calibration of the `{calibration['protocol']}` protocol",
        "",
        (
            f"Per task and setting: LeRobot `diffusion` on the state only ({METHODS[blind].label}) and with the "
            f"camera ({METHODS[rgb].label}), same demos and evaluation seeds. A setting is chosen when the blind "
            f"policy scores at most {100 * calibration['blind_max']:.0f}% and the camera policy "
            f"{100 * low:.0f}-{100 * high:.0f}% (the grid is tried in order), else the closest one. Generated from "
            "`calibration.json`."
        ),
        "",
        "| task | difficulty | demos | steps x batch | blind [95% CI] | RGB [95% CI] | train s (blind, RGB) | chosen |",
        "|---|---|---|---|---|---|---|---|",
    ]
    difficulties = calibration.get("difficulties", {})
    for task, runs in calibration["runs"].items():
        chosen = calibration["chosen"].get(task, {})
        for key, r in runs.items():
            s = r["setting"]
            mark = ("yes" if chosen.get("in_target") else "yes (out of target)") if chosen.get("key") == key else ""
            seconds = ", ".join(
                "—" if m not in r else "earlier" if r[m]["train_seconds"] is None else f"{r[m]['train_seconds']:.0f}"
                for m in (blind, rgb)
            )
            named = difficulties.get(s["difficulty"], {}).get(task)
            level = s["difficulty"] + (f" `{json.dumps(named)}`" if named else "")
            out.append(
                f"| {task} | {level} | {s['demos']} | {s['steps']} x {r['batch_size']} | {_cell(r.get(blind))} | {_cell(r.get(rgb))} | "
                f"{seconds} | {mark} |"
            )
    return "\n".join(out) + "\n"
