"""The Markdown report, generated from the results JSON only: success tables, robustness, targets, diagnostics."""

from __future__ import annotations

from .methods import METHODS, SINGLE_EXPERTS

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


def targets(results: dict) -> list[dict]:
    """Each paper-claim target: what it compares, the measured values and whether it holds (None: not measured)."""
    hemi = mean_success(results, "hemidiff")
    singles = {m: mean_success(results, m) for m in SINGLE_EXPERTS if mean_success(results, m) is not None}
    best = max(singles, key=singles.get) if singles else None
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
    rob = results.get("robustness", {})
    for pert in results["protocol_settings"]["robustness"]["failed_modality"]:
        for task in results["protocol_settings"]["robustness"]["tasks"]:
            loss = {}
            for m in ("hemidiff", "feature_concat"):
                nominal, perturbed = results["cells"].get(m, {}).get(task), rob.get(m, {}).get(task, {}).get(pert)
                if nominal and perturbed:
                    loss[m] = nominal["success_rate"] - perturbed["success_rate"]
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
    return rows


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
            f"Machine: {results['machine']}. Generated from `results.json` by `benchmarks/reproduce.py`; every number "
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
        out += [
            "",
            f"## Robustness on {task} (Fig. 11(a) analog; eval-only reruns of the same checkpoints)",
            "",
            "| method | nominal | " + " | ".join(perts) + " |",
            "|---|---|" + "---|" * len(perts),
        ]
        for m in p["robustness"]["methods"]:
            if m in results["methods"]:
                out.append(
                    f"| {METHODS[m].label} | {_cell(results['cells'].get(m, {}).get(task))} | "
                    + " | ".join(_cell(rob.get(m, {}).get(task, {}).get(x)) for x in perts)
                    + " |"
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
            (
                "Training length and data per task are in the settings table above. Router weights: mean per arm "
                "over one evaluation-seed episode of the HemiDiff checkpoint; cosine: mean pairwise cosine "
                "similarity of the experts' noise predictions on the same noisy chunk (t at 10%, 50%, 100% of the "
                "schedule) at every chunk of that episode (near 1: the experts agree and composition adds little)."
            ),
            "",
            "| task | episode success | router weights left | router weights right | expert cosine |",
            "|---|---|---|---|---|",
        ]
        for task, d in results.get("diagnostics", {}).items():
            fmt = lambda w: ", ".join(f"{k} {v:.2f}" for k, v in w.items())
            out.append(
                f"| {task} | {d['success']} | {fmt(d['router_weights_mean']['left'])} | "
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
    """The calibration runs (LeRobot diffusion per task and setting) and the setting chosen per task."""
    low, high = calibration["target"]
    out = [
        f"# Calibration of the `{calibration['protocol']}` protocol",
        "",
        (
            f"LeRobot `diffusion` (RGB) per task; a setting is chosen when its success is in [{100 * low:.0f}%, "
            f"{100 * high:.0f}%] (the grid is tried in order, cheapest first), else the one closest to the middle."
        ),
        "",
        "| task | difficulty | demos | steps | success [95% CI] | train s | chosen |",
        "|---|---|---|---|---|---|---|",
    ]
    for task, runs in calibration["runs"].items():
        chosen = calibration["chosen"].get(task, {})
        for key, r in runs.items():
            s = r["setting"]
            mark = ("yes" if chosen.get("in_target") else "yes (out of target)") if chosen.get("key") == key else ""
            out.append(
                f"| {task} | {s['difficulty']} | {s['demos']} | {s['steps']} | {_cell(r)} | "
                f"{'earlier' if r['train_seconds'] is None else r['train_seconds']} | {mark} |"
            )
    return "\n".join(out) + "\n"
