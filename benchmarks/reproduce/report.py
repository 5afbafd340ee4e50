"""The Markdown report, generated from the results JSON only: success tables, robustness (with the single experts,
the oracle router and the retrained router), paired tests, targets, router weights, diagnostics, provenance."""

from __future__ import annotations

import json

from .heterogeneous import COMPOSED as HETEROGENEOUS_COMPOSED, REFERENCES as HETEROGENEOUS_REFERENCES
from .heterogeneous import ROUTED as HETEROGENEOUS_ROUTED, ROWS as HETEROGENEOUS_ROWS
from .methods import METHODS, SINGLE_EXPERTS, same_kind_corruptions
from .stats import mcnemar_exact, summarize

TARGETS = {"over_best_single_expert": 0.10, "over_feature_concat": 0.08, "failed_modality_loss_ratio": 0.5,
           "over_diffusion": 0.10, "over_diffusion_p": 0.05, "parity_p": 0.2, "perturbed_min": 0.6,
           "perturbed_drop_ratio": 0.5}
"""HemiDiff full >= best single expert + 10 points and >= Feature Concat + 8; under a failed modality it loses at
most half of what Feature Concat loses. HemiDiff >= LeRobot diffusion-RGB + 10 points pooled over the tasks with
exact McNemar p < 0.05; each expert of `EXPERT_PARITY` within its points of LeRobot diffusion-RGB, or paired
p > 0.2; under each of `PERTURBED_TARGETS` HemiDiff >= 60% and its drop from nominal at most half of LeRobot
diffusion-RGB's."""
EXPERT_PARITY = {"expert_rgb": 0.06, "expert_pointcloud": 0.10}
"""Single expert -> how far (points of success, pooled over the tasks) it may be from LeRobot diffusion-RGB."""
PERTURBED_TARGETS = ("occlusion", "lighting", "viewpoint_shift")
"""The protocol perturbations under which HemiDiff must keep 60% and lose at most half of LeRobot diffusion-RGB's
drop (on each robustness task)."""
ROUTER_TRACES = {"hemidiff": "diagnostics", "hemidiff_robust": "diagnostics_retrained"}
"""Method whose router is traced over one episode per task and case -> the ledger table of its traces
([task][case])."""
ORACLE = "oracle router: any single expert succeeds"
"""The label of the computed row: per seed, success if any single expert of the table succeeds on that seed."""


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


def cell_of(results: dict, method: str, task: str, perturbation: str | None = None) -> dict | None:
    """Method `method`'s cell on `task`: nominal (`perturbation` None) or under a robustness perturbation."""
    if perturbation is None:
        return results["cells"].get(method, {}).get(task)
    return results.get("robustness", {}).get(method, {}).get(task, {}).get(perturbation)


def pooled(results: dict, a: str, b: str, perturbation: str | None = None,
           tasks: list[str] | None = None) -> tuple[list[bool], list[bool]] | None:
    """Methods `a` and `b`'s per-episode outcomes, nominal or under `perturbation`, concatenated over `tasks`
    (default: the ledger's tasks); None unless both have every one of those tasks on the same seeds."""
    outcomes: tuple[list[bool], list[bool]] = ([], [])
    for task in tasks or results["tasks"]:
        x, y = cell_of(results, a, task, perturbation), cell_of(results, b, task, perturbation)
        if not x or not y or not x.get("seeds") or x["seeds"] != y.get("seeds"):
            return None
        outcomes[0].extend(x["per_episode"])
        outcomes[1].extend(y["per_episode"])
    return outcomes


def _mcnemar_text(pair: tuple[list[bool], list[bool]] | None) -> str:
    """An exact McNemar test of a pair of outcome lists as text ('' when there is no pair)."""
    if not pair:
        return ""
    t = mcnemar_exact(*pair)
    return f"McNemar: {t['a_only']} vs {t['b_only']} of {len(pair[0])}, p = {t['p_value']:.3g}"


def _rate(outcomes: list[bool]) -> float:
    return sum(outcomes) / len(outcomes)


def _at_least(a: float, b: float) -> bool:
    """a >= b, up to float rounding (rates and their differences are ratios of episode counts)."""
    return round(a - b, 9) >= 0


def oracle(results: dict, task: str, perturbation: str | None = None) -> dict | None:
    """The oracle router on `task`, nominal or under `perturbation`: on each seed, success if any single expert of
    the robustness table succeeds on that seed (what a router that always picked a successful expert would score).
    None unless each of those experts has that cell, all on the same seeds."""
    experts = [m for m in results["protocol_settings"]["robustness"]["methods"] if m in SINGLE_EXPERTS]
    cells = [cell_of(results, m, task, perturbation) for m in experts]
    if not cells or not all(c and c.get("seeds") for c in cells) or any(c["seeds"] != cells[0]["seeds"] for c in cells):
        return None
    per_episode = [any(c["per_episode"][i] for c in cells) for i in range(len(cells[0]["seeds"]))]
    return {**summarize(per_episode), "per_episode": per_episode, "seeds": cells[0]["seeds"], "experts": experts}


def _target(target: str, hemidiff: float | None, reference: float | None, test: str, holds: bool | None) -> dict:
    return {"target": target, "hemidiff": hemidiff, "reference": reference, "test": test, "holds": holds}


def _perturbed_targets(results: dict) -> list[dict]:
    """Under each of `PERTURBED_TARGETS` on each robustness task: HemiDiff >= 60% (its Wilson interval beside), and
    its drop from nominal at most half of LeRobot diffusion-RGB's (the two paired under the perturbation)."""
    rows, settings = [], results["protocol_settings"]["robustness"]
    for task in settings["tasks"]:
        for pert in (x for x in PERTURBED_TARGETS if x in settings["perturbations"]):
            hemi, dp = (cell_of(results, m, task, pert) for m in ("hemidiff", "diffusion"))
            low, high = hemi["ci95"] if hemi else (None, None)
            rows.append(_target(
                f"{task}, {pert}: HemiDiff >= {100 * TARGETS['perturbed_min']:.0f}%",
                hemi and hemi["success_rate"], TARGETS["perturbed_min"],
                f"Wilson 95% [{100 * low:.0f}, {100 * high:.0f}]" if hemi else "",
                None if not hemi else _at_least(hemi["success_rate"], TARGETS["perturbed_min"]),
            ))
            drops = {}
            for m, perturbed in (("hemidiff", hemi), ("diffusion", dp)):
                nominal = cell_of(results, m, task)
                if nominal and perturbed:
                    drops[m] = nominal["success_rate"] - perturbed["success_rate"]
            rows.append(_target(
                f"{task}, {pert}: HemiDiff's drop from nominal <= half of LeRobot diffusion-RGB's",
                drops.get("hemidiff"), drops.get("diffusion"),
                _mcnemar_text(pooled(results, "hemidiff", "diffusion", pert, [task])),
                None if len(drops) < 2 else
                _at_least(TARGETS["perturbed_drop_ratio"] * max(drops["diffusion"], 0.0), drops["hemidiff"]),
            ))
    return rows


def targets(results: dict) -> list[dict]:
    """Each paper-claim target: what it compares, the measured values, its paired test (text, '' where none) and
    whether it holds (None: not measured)."""
    hemi = mean_success(results, "hemidiff")
    best = best_single_expert(results)
    singles = {best: mean_success(results, best)} if best else {}
    concat = mean_success(results, "feature_concat")
    rows = [
        _target(
            f"HemiDiff >= best single expert ({best or 'none run'}) + 10 points", hemi, singles.get(best),
            _mcnemar_text(best and pooled(results, "hemidiff", best)),
            None if hemi is None or best is None else _at_least(hemi, singles[best] + TARGETS["over_best_single_expert"]),
        ),
        _target(
            "HemiDiff >= Feature Concat + 8 points", hemi, concat,
            _mcnemar_text(pooled(results, "hemidiff", "feature_concat")),
            None if hemi is None or concat is None else _at_least(hemi, concat + TARGETS["over_feature_concat"]),
        ),
    ]
    pair = pooled(results, "hemidiff", "diffusion")
    rows.append(_target(
        f"Nominal, pooled over the tasks: HemiDiff >= LeRobot diffusion-RGB + {100 * TARGETS['over_diffusion']:.0f} "
        f"points with p < {TARGETS['over_diffusion_p']}",
        pair and _rate(pair[0]), pair and _rate(pair[1]), _mcnemar_text(pair),
        None if not pair else _at_least(_rate(pair[0]), _rate(pair[1]) + TARGETS["over_diffusion"])
        and mcnemar_exact(*pair)["p_value"] < TARGETS["over_diffusion_p"],
    ))
    sensors = results["protocol_settings"]["sensors"]["modalities"]
    for expert, points in EXPERT_PARITY.items():
        if expert.removeprefix("expert_") not in sensors:
            continue
        pair = pooled(results, expert, "diffusion")
        rows.append(_target(
            f"Nominal, pooled over the tasks: {METHODS[expert].label} within {100 * points:.0f} points of LeRobot "
            f"diffusion-RGB (or p > {TARGETS['parity_p']})",
            pair and _rate(pair[0]), pair and _rate(pair[1]), _mcnemar_text(pair),
            None if not pair else _at_least(points, abs(_rate(pair[0]) - _rate(pair[1])))
            or mcnemar_exact(*pair)["p_value"] > TARGETS["parity_p"],
        ))
    rows += _perturbed_targets(results)
    for (task, pert), pairs in _failed_modality_cells(results).items():
        loss = {m: nominal["success_rate"] - perturbed["success_rate"] for m, (nominal, perturbed) in pairs.items()}
        holds = None
        if len(loss) == 2:
            holds = _at_least(TARGETS["failed_modality_loss_ratio"] * max(loss["feature_concat"], 0.0), loss["hemidiff"])
        rows.append(_target(
            f"{task}, {pert}: HemiDiff loss <= half of Feature Concat's loss", loss.get("hemidiff"),
            loss.get("feature_concat"), _mcnemar_text(pooled(results, "hemidiff", "feature_concat", pert, [task])),
            holds,
        ))
    for task, het in results.get("heterogeneous", {}).items():
        composed = het.get(HETEROGENEOUS_ROUTED[0])
        for other in HETEROGENEOUS_REFERENCES:
            reference = het.get(other)
            same = composed and reference and composed.get("seeds") and composed["seeds"] == reference.get("seeds")
            rows.append(_target(
                f"{task}, heterogeneous data: HemiDiff (router trained on the paired demos) > "
                f"{HETEROGENEOUS_ROWS[other]}",
                composed["success_rate"] if composed else None, reference["success_rate"] if reference else None,
                _mcnemar_text(same and (composed["per_episode"], reference["per_episode"])),
                None if not composed or not reference else composed["success_rate"] > reference["success_rate"],
            ))
    return rows


def best_single_expert(results: dict) -> str | None:
    """The single-expert row with the highest mean success over the tasks (None if none has every task)."""
    singles = {m: mean_success(results, m) for m in SINGLE_EXPERTS if mean_success(results, m) is not None}
    return max(singles, key=singles.get) if singles else None


def paired(results: dict) -> list[dict]:
    """HemiDiff against LeRobot diffusion-RGB, the best single expert and Feature Concat on the same seeds: per task
    and pooled over the tasks, the episodes only HemiDiff solved, only the other solved, and the exact McNemar p-value."""
    rows = []
    for other in (m for m in ("diffusion", best_single_expert(results), "feature_concat") if m):
        tasks = [t for t in results["tasks"] if pooled(results, "hemidiff", other, tasks=[t])]
        groups = [(t, [t]) for t in tasks] + ([("all tasks", tasks)] if len(tasks) > 1 else [])
        for label, group in groups:
            a, b = pooled(results, "hemidiff", other, tasks=group)
            rows.append({"other": other, "tasks": label, "hemidiff": _rate(a), "reference": _rate(b), "n": len(a),
                         **mcnemar_exact(a, b)})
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


def _weights(values: dict[str, float]) -> str:
    """Named values as `name 0.42, ...` (a pair `a|b` as `a/b`)."""
    return ", ".join(f"{k.replace('|', '/')} {v:.2f}" for k, v in values.items())


def _router_retraining(p: dict) -> list[str]:
    """What the retrained router saw: every corruption of its training, and per robustness perturbation those of
    the same kind (`methods.SAME_KIND_CORRUPTIONS`), or that no training saw its kind."""
    r = p["router_retraining"]
    out = [
        "",
        f"## {METHODS['hemidiff_robust'].label}",
        "",
        (f"The HemiDiff checkpoint of each task, its experts frozen, its router retrained alone for {r['steps']} steps "
         "on the same demos with the composed denoising loss (`--policy.train_router_only=true`), each training sample "
         "corrupted in at most one modality (`--policy.router_corruptions`, docs/robustness.md) by one of: "
         + ", ".join(f"`{c}`" for c in r["corruptions"]) + "."),
        "",
        "| perturbation | env perturbations | training corruptions of the same kind |",
        "|---|---|---|",
    ]
    for name, settings in p["robustness"]["perturbations"].items():
        same = same_kind_corruptions(settings, r["corruptions"])
        seen = ", ".join(f"`{c}`" for c in same) if same else "none: no training saw this kind"
        out.append(f"| {name} | {', '.join(f'`{k}`' for k in settings)} | {seen} |")
    return out


def _router_weights(results: dict) -> list[str]:
    """The table of each traced router's mean weights per arm (`ROUTER_TRACES`) per task and case ([] if none)."""
    traced = [(method, task, case, d) for method, table in ROUTER_TRACES.items()
              for task, cases in results.get(table, {}).items() for case, d in cases.items()]
    if not traced:
        return []
    out = ["| router of | task | case | episode success | left arm | right arm |", "|---|---|---|---|---|---|"]
    for method, task, case, d in traced:
        w = d["router_weights_mean"]
        out.append(f"| {METHODS[method].label} | {task} | {case} | {d['success']} | {_weights(w['left'])} | "
                   f"{_weights(w['right'])} |")
    return out


def cell_records(results: dict) -> list[tuple[str, dict | None]]:
    """Every cell of the ledger (success, robustness, heterogeneous, router traces, diagnostics) by its path, with
    its `provenance` (None: recorded before cells kept one)."""
    tables = {"cells": 2, "robustness": 3, "heterogeneous": 2, "heterogeneous_router": 2,
              **{table: 2 for table in ROUTER_TRACES.values()}}
    found = []

    def walk(path: list[str], node: dict, depth: int) -> None:
        for key, value in node.items():
            if depth == 1:
                found.append((" / ".join([*path, key]), value.get("provenance")))
            else:
                walk([*path, key], value, depth - 1)

    for table, depth in tables.items():
        walk([table], results.get(table, {}), depth)
    return found


def _provenance(results: dict) -> list[str]:
    """Per commit: the cells evaluated at it (first and last start time) and the cells whose checkpoint was trained
    at it; the cells recorded before cells kept their provenance."""
    commits: dict[str, dict] = {}
    unrecorded = untrained = 0
    for _, record in cell_records(results):
        if not record:
            unrecorded += 1
            continue
        evaluation, training = record["evaluation"], record["training"]
        c = commits.setdefault(evaluation["git_commit"], {"evaluated": [], "trained": 0})
        c["evaluated"].append(evaluation["started_at"])
        if training:
            commits.setdefault(training["git_commit"], {"evaluated": [], "trained": 0})["trained"] += 1
        else:
            untrained += 1
    if not commits:
        return []
    out = ["", "## Provenance", "",
           ("Each cell records the commit, time and load average of its evaluation and of the training of its "
            "checkpoint (`provenance` in the ledger)."), "",
           "| commit | cells evaluated | evaluations started | cells whose checkpoint was trained |", "|---|---|---|---|"]
    for commit, c in commits.items():
        span = f"{min(c['evaluated'])} to {max(c['evaluated'])}" if c["evaluated"] else ""
        out.append(f"| {commit or 'outside git'} | {len(c['evaluated'])} | {span} | {c['trained']} |")
    if unrecorded or untrained:
        out += ["", f"Without a record: {unrecorded} cells (evaluated before cells kept one), {untrained} checkpoints "
                "(trained before checkpoints kept one)."]
    return out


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
    perts = list(p["robustness"]["perturbations"])
    for task in p["robustness"]["tasks"]:
        rows = {METHODS[m].label: [cell_of(results, m, task, x) for x in (None, *perts)]
                for m in p["robustness"]["methods"] if m in results["methods"]}
        experts = [m for m in p["robustness"]["methods"] if m in SINGLE_EXPERTS]
        if experts:
            rows[ORACLE] = [oracle(results, task, x) for x in (None, *perts)]
        out += [
            "",
            f"## Robustness on {task} (Fig. 11(a) analog; eval-only reruns of the same checkpoints)",
            "",
            "| method | nominal | " + " | ".join(perts) + " |",
            "|---|---|" + "---|" * len(perts),
            *(f"| {label} | " + " | ".join(map(_cell, row)) + " |" for label, row in rows.items()),
            "",
            f"Change from nominal on {task}, in points of success (relative change in parentheses):",
            "",
            "| method | " + " | ".join(perts) + " |",
            "|---|" + "---|" * len(perts),
            *(f"| {label} | " + " | ".join(_drop(row[0], x) for x in row[1:]) + " |" for label, row in rows.items()),
        ]
        if experts:
            out += ["", (f"{ORACLE}: on each seed, success if any of {', '.join(METHODS[m].label for m in experts)} "
                         "succeeds on it (— where one of them is missing, or their seeds differ); what a router "
                         "choosing among the experts could reach at most.")]
    if "router_retraining" in p and "hemidiff_robust" in results["methods"]:
        out += _router_retraining(p)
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
    weights = _router_weights(results)
    if weights:
        out += ["", "## Router weights under each perturbation",
                "", ("The mean router weight per arm and expert over one episode (the diagnostics seed, outside the "
                     "evaluation seeds) of HemiDiff and of its retrained router, nominal and under each robustness "
                     "perturbation."), "", *weights]
    rows = targets(results)
    out += ["", "## Targets", "",
            ("Measured: HemiDiff's success (or the named expert's; for a drop or a loss, nominal minus perturbed), in "
             "%. Paired test: exact McNemar of the measured method against the reference on the same seeds (under "
             "the perturbation, for a perturbation's row): the episodes only the first solved vs only the second."),
            "", "| target | measured | reference | paired test | holds |", "|---|---|---|---|---|"]
    for r in rows:
        verdict = {True: "yes", False: "**NO**", None: "not measured"}[r["holds"]]
        out.append(f"| {r['target']} | {_pct(r['hemidiff'])} | {_pct(r['reference'])} | {r['test']} | {verdict} |")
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
            out.append(
                f"| {task} | {case} | {d['success']} | {_weights(d['router_weights_mean']['left'])} | "
                f"{_weights(d['router_weights_mean']['right'])} | {_weights(d['expert_cosine_mean'])} |"
            )
    out += _provenance(results)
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
