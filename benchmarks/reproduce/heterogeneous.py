"""Heterogeneous data (paper Section IV-D analog): experts trained on different datasets, composed without retraining.

An RGB expert is trained on N demos recorded with RGB only; a tactile expert on N / ratio other demos recorded with
RGB and tactile (the paired set). `hemidiff-compose` merges the two (the datasets share normalisation statistics,
`hemidiff-compose --share-stats`, before any training); its router is then trained on the paired set alone
(`--policy.train_router_only=true`) or replaced by fixed equal weights. A second router is trained on as many other
paired demos, which neither expert was trained on: on an expert's own training demos its error is lower than anywhere
else, and a router fitted there learns that. Feature Concat is trained on the paired set, the only data that has both
modalities. Every row is evaluated by lerobot-eval on the protocol's seeds, with success and the stage each episode
reached; each trained router's weights are traced over one episode.
"""

from __future__ import annotations

import shutil
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from lerobot.datasets.utils import STATS_PATH

from lerobot_hemidiff.workflows.compose import UNSHARED_STATS_PATH

from . import cells, records
from .diagnostics import rollout_diagnostics

ROWS = {
    "rgb_expert": "RGB expert alone (N RGB demos)",
    "hemidiff_router": "HemiDiff: RGB + tactile experts composed, router trained on the paired demos",
    "hemidiff_router_heldout": "HemiDiff: the same experts, router trained on as many other paired demos (seen by "
    "neither expert)",
    "hemidiff_fixed": "HemiDiff: the same experts, fixed equal weights",
    "feature_concat_paired": "Feature Concat on the paired demos",
}
"""Row name -> label, in table order."""
ROUTED = ("hemidiff_router", "hemidiff_router_heldout")
"""The rows whose router was trained (their weights over one episode go next to the table); the first is the paper's
procedure, the router trained on the paired demos."""
COMPOSED = (*ROUTED, "hemidiff_fixed")
"""The rows that compose the two experts."""
REFERENCES = ("rgb_expert", "feature_concat_paired")
"""What the composed rows are compared with on the same seeds."""


def checkpoints(
    work: Path, protocol: dict, task: str, setting: dict, jobs: int = 1
) -> dict[str, tuple[Path, list[str]]]:
    """Each row's checkpoint and evaluation flags (datasets, stats sharing, trainings and composition, each skipped
    when done); the RGB expert, the tactile expert and Feature Concat train `jobs` at a time, the routers as soon as
    both experts are trained."""
    h, hemidiff = protocol["heterogeneous"], [f"--config_path={cells.config_path(protocol, 'hemidiff')}"]
    difficulty, n, steps = setting["difficulty"], setting["demos"], setting["steps"]
    paired_n = max(2, n // h["paired_ratio"])
    tag = f"{task}__{difficulty}_{n}demos"
    rgb_data = cells.demos(work, protocol, task, difficulty, n, ["rgb"], seed=0, name=f"hetero_rgb__{tag}")
    paired_data = cells.demos(
        work, protocol, task, difficulty, paired_n, ["rgb", "tactile"], seed=h["paired_seed"], name=f"hetero_paired__{tag}"
    )
    heldout_data = cells.demos(
        work, protocol, task, difficulty, paired_n, ["rgb", "tactile"], seed=h["heldout_seed"],
        name=f"hetero_heldout__{tag}",
    )
    shared = work / "data" / f"hetero_stats_shared__{tag}"
    if not shared.exists():
        cells.run([sys.executable, "-m", "lerobot_hemidiff.cli.compose", "--share-stats", rgb_data, paired_data],
                  work / "logs" / f"share_stats__{tag}.log")
        shared.touch()
    if not (heldout_data / UNSHARED_STATS_PATH).exists():  # the experts' statistics, as the paired set has them
        shutil.copyfile(heldout_data / STATS_PATH, heldout_data / UNSHARED_STATS_PATH)
        shutil.copyfile(paired_data / STATS_PATH, heldout_data / STATS_PATH)

    def expert(modality: str, data: Path) -> Path:
        flags = [*hemidiff, f'--policy.modalities=["{modality}"]']
        return cells.lerobot_train(work, protocol, work / "train" / f"hetero_{modality}__{tag}_{steps}steps", steps,
                                   flags, data)[0]

    def feature_concat() -> Path:
        return cells.lerobot_train(
            work, protocol, work / "train" / f"hetero_concat__{tag}_{steps}steps", steps,
            [*hemidiff, '--policy.modalities=["rgb","tactile"]', "--policy.feature_concat=true"],
            paired_data,
        )[0]

    def compose(name: str, *router: str) -> Path:
        out = work / "train" / f"hetero_{name}__{tag}_{steps}steps"
        if not (out / "model.safetensors").exists():
            span, log = records.Span(), work / "logs" / f"compose_{name}__{tag}.log"
            cells.run([sys.executable, "-m", "lerobot_hemidiff.cli.compose", "--expert", f"rgb={rgb}", "--expert",
                       f"tactile={tactile}", "--reference-dataset", paired_data, *router, "--out", out], log)
            records.write_training(out, span.finish(log=str(log.relative_to(work))))
        return out

    with ThreadPoolExecutor(jobs) as pool:  # the longest (Feature Concat) first, the router beside it
        trainings = [pool.submit(feature_concat), pool.submit(expert, "rgb", rgb_data),
                     pool.submit(expert, "tactile", paired_data)]
        rgb, tactile = trainings[1].result(), trainings[2].result()

        def router(name: str, data: Path) -> Path:
            return cells.lerobot_train(
                work, protocol, work / "train" / f"hetero_{name}__{tag}_{steps}steps", h["router_steps"],
                [f"--policy.path={compose('composed')}", "--policy.train_router_only=true",
                 *cells.training_fields(protocol, "hemidiff")], data,
            )[0]

        routers = {"hemidiff_router": router("router", paired_data),
                   "hemidiff_router_heldout": router("router_heldout", heldout_data)}
        fixed = compose("composed_fixed", "--router-mode", "fixed", "--fixed-weights", "0.5", "0.5")
        concat = trainings[0].result()
    no_guidance = "--policy.coordination_lambda=0"
    return {
        "rgb_expert": (rgb, [no_guidance]),
        **{row: (checkpoint, []) for row, checkpoint in routers.items()},
        "hemidiff_fixed": (fixed, []),
        "feature_concat_paired": (concat, [no_guidance]),
    }


def evaluate_row(work: Path, protocol: dict, task: str, setting: dict, row: str) -> dict:
    """lerobot-eval of one row on the protocol's seeds, the env observing RGB and tactile."""
    checkpoint, flags = checkpoints(work, protocol, task, setting)[row]
    return cells.run_eval(
        work, protocol, task, checkpoint, setting["difficulty"], protocol["eval"]["episodes"],
        label=f"hetero_{row}", modalities=("rgb", "tactile"), flags=flags,
    )


def router_weights(work: Path, protocol: dict, task: str, setting: dict, row: str) -> dict:
    """A trained-router row's weights per arm and its experts' agreement over one episode from the diagnostics seed
    (`diagnostics.rollout_diagnostics`)."""
    checkpoint, _ = checkpoints(work, protocol, task, setting)[row]
    return rollout_diagnostics(checkpoint, protocol, task, setting["difficulty"], protocol["diagnostics"]["seed"])
