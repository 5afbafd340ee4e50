"""PNG plots generated from the results JSON: success with intervals, robustness (with the oracle router), router weights
over an episode."""

from __future__ import annotations

from pathlib import Path

from .methods import METHODS, SINGLE_EXPERTS
from .report import ORACLE, oracle


def _bars(ax, groups: list[str], series: dict[str, list[dict | None]]) -> None:
    """Grouped bars of success rates with Wilson error bars; missing cells are left empty."""
    import numpy as np

    width = 0.8 / max(1, len(series))
    for k, (name, cells) in enumerate(series.items()):
        x = np.arange(len(groups)) + k * width
        rate = [100 * c["success_rate"] if c else np.nan for c in cells]
        err = [
            [100 * (c["success_rate"] - c["ci95"][0]) if c else 0 for c in cells],
            [100 * (c["ci95"][1] - c["success_rate"]) if c else 0 for c in cells],
        ]
        ax.bar(x, rate, width, yerr=err, capsize=2, label=name)
    ax.set_xticks(np.arange(len(groups)) + 0.4 - width / 2, groups, rotation=15)
    ax.set_ylabel("success (%)")
    ax.set_ylim(0, 105)
    ax.legend(fontsize=6, ncol=2)


def write_plots(results: dict, out: Path) -> None:
    """success.png, robustness.png and (when diagnostics ran) router_weights.png in `out`: the router plot task's
    traces nominal and under the protocol's `diagnostics.perturbation`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks, rob = results["tasks"], results["protocol_settings"]["robustness"]
    fig, ax = plt.subplots(figsize=(10, 4))
    _bars(
        ax, tasks, {METHODS[m].label: [results["cells"].get(m, {}).get(t) for t in tasks] for m in results["methods"]}
    )
    ax.set_title(f"success per task ({results['protocol']} protocol)")
    fig.tight_layout()
    fig.savefig(out / "success.png", dpi=120)
    plt.close(fig)

    perts = ["nominal", *rob["perturbations"]]
    fig, axes = plt.subplots(1, len(rob["tasks"]), figsize=(10, 4), squeeze=False)
    for ax, task in zip(axes[0], rob["tasks"], strict=True):
        series = {}
        for m in (m for m in rob["methods"] if m in results["methods"]):
            nominal = results["cells"].get(m, {}).get(task)
            by_pert = results.get("robustness", {}).get(m, {}).get(task, {})
            series[METHODS[m].label] = [nominal, *(by_pert.get(x) for x in perts[1:])]
        if any(m in SINGLE_EXPERTS for m in rob["methods"]):
            series[ORACLE] = [oracle(results, task, x) for x in (None, *perts[1:])]
        _bars(ax, perts, series)
        ax.set_title(f"robustness on {task}")
    fig.tight_layout()
    fig.savefig(out / "robustness.png", dpi=120)
    plt.close(fig)

    diag = results["protocol_settings"]["diagnostics"]
    cases = results.get("diagnostics", {}).get(diag["router_plot_task"], {})
    cases = {k: v for k, v in cases.items() if v["chunks"] and k in ("nominal", diag.get("perturbation"))}
    if cases:
        from lerobot_hemidiff.workflows import router_trace

        router_trace.plot(cases, out / "router_weights.png", next(iter(cases.values()))["task"])
