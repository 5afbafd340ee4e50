"""Expert parity: HemiDiff's single experts against LeRobot `diffusion` with the camera, over training seeds.

    .venv/bin/python -m benchmarks.reproduce.parity --protocol cpu --seeds 0 1 2 --jobs 2
    .venv/bin/python -m benchmarks.reproduce.parity --protocol cpu --variants hemidiff_rgb_no_ema --seeds 0
    .venv/bin/python -m benchmarks.reproduce.parity --protocol cpu --variants pointcloud_dp3 --seeds 0 \
        --perturbations lighting
    .venv/bin/python -m benchmarks.reproduce.parity --protocol cpu --report-only

Every variant trains with `lerobot-train` on the protocol's calibrated setting of its first task (difficulty, demos,
steps; the same `hemidiff-demos` dataset as the runner's cells, or the same demos recorded with the variant's own sensor
settings: cloud size, image size, the env's crop box) with `--seed=<seed>`, and is evaluated by lerobot-eval on the
protocol's fixed evaluation seeds, and under each `--perturbations` (the protocol's robustness perturbations, by name).
A HemiDiff variant is one expert trained alone and evaluated unguided (`coordination_lambda=0`): the RGB expert with
LeRobot diffusion's random crop (the DP analog) or an ablation of it, or a point-cloud expert: the DP3 analog (xyz only,
the env's 1,024 points cropped above the table, 512 kept by farthest-point sampling) and its ablations (colour, cloud
size, crop, augmentation, the env cropping before it samples, a 96x128 depth image). The spread between training seeds
says how large a gap must be before it means anything; variants are compared with LeRobot diffusion on the same training
seed and evaluation seeds (exact McNemar, per seed and pooled over seeds). Resumable: a (variant, seed) cell in
parity.json is never redone; a missing perturbation is evaluated on its checkpoint. Writes parity.json and parity.md
under benchmarks/results/reproduce/<protocol>/ after every cell.
"""

from __future__ import annotations

import argparse
import json
import os
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path

from gym_bimanual.constants import CAMERAS, WORKSPACE_BOX

from .. import provenance
from . import cells, records
from .stats import mcnemar_exact


def diffusion_crop(protocol: dict) -> list[int] | None:
    """The image crop (random in training, centre at evaluation) the protocol's config gives LeRobot diffusion."""
    return json.loads(cells.config_path(protocol, "diffusion").read_text())["policy"].get("crop_shape")


def rgb_expert(protocol: dict) -> str:
    """HemiDiff's single RGB expert as a `--policy.experts` value, with LeRobot diffusion's crop (`diffusion_crop`)."""
    return json.dumps([{"name": "rgb", "modality": "rgb", "crop_shape": diffusion_crop(protocol)}])


@dataclass(frozen=True)
class Variant:
    """One row: a policy type trained with the protocol's config for it plus `flags`, evaluated with `eval_flags`."""

    label: str
    policy_type: str
    flags: tuple[str, ...] = ()
    """lerobot-train flags; `{experts}` stands for `rgb_expert(protocol)`."""
    eval_flags: tuple[str, ...] = ()
    sensors: dict = field(default_factory=dict)
    """The protocol's `sensors` fields this variant's demos and evaluation change (`SENSOR_FIELDS`): another
    `num_points`, `image_size`, `cameras` (the views rendered, and fused into the point cloud), or an env
    `workspace_box` (the env crops its cloud before farthest-point sampling)."""
    same_sensors_reference: str | None = None
    """The LeRobot diffusion variant on this variant's cameras, which it is paired with too (besides `REFERENCE`)."""


LEROBOT_DIFFUSION_OPTIMIZER = (
    "--use_policy_training_preset=false",
    "--optimizer.type=adam", "--optimizer.lr=1e-4", "--optimizer.betas=[0.95,0.999]", "--optimizer.eps=1e-8",
    "--optimizer.weight_decay=1e-6", "--optimizer.grad_clip_norm=10",
    "--scheduler.type=diffuser", "--scheduler.name=cosine", "--scheduler.num_warmup_steps=500",
)
"""lerobot-train flags giving any policy LeRobot diffusion's optimiser and LR schedule presets (its
`get_optimizer_preset` / `get_scheduler_preset` with DiffusionConfig's defaults; tests/policy/test_lerobot_parity.py
checks the values)."""


LEROBOT_NORMALIZATION = ("--policy.normalization_min_range=0", "--policy.normalization_min_std=0")
"""HemiDiff's normalisation without its floors on narrow ranges and small standard deviations: LeRobot's."""


def _hemidiff(label: str, *flags: str, sensors: dict | None = None) -> Variant:
    """A single HemiDiff expert evaluated unguided: the RGB expert (`rgb_expert`) unless `flags` give experts."""
    experts = () if any(f.startswith("--policy.experts=") for f in flags) else ("--policy.experts={experts}",)
    return Variant(label, "hemidiff", (*experts, *flags), ("--policy.coordination_lambda=0",), dict(sensors or {}))


ABOVE_TABLE = [[*WORKSPACE_BOX[0][:2], 0.008], list(WORKSPACE_BOX[1])]
"""The env's default crop box with the table top cut away: points at least 8 mm above the table (its top is z = 0)."""
POINT_AUGMENTATION = {"point_jitter_std": 0.002, "point_dropout": 0.1}
"""The point-cloud ablation's augmentation: 2 mm of xyz noise and 10% of the points dropped. No random translation:
it would move the scene against the absolute joint-position actions."""


def _pointcloud(label: str, env_points: int | None = None, sensors: dict | None = None, **fields) -> Variant:
    """A single point-cloud expert (`ExpertSpec` fields `fields`) trained alone, on clouds of `env_points` points
    (None: the protocol's) and the other `sensors` changes."""
    expert = {"name": "pointcloud", "modality": "pointcloud", **fields}
    sensors = {**({"num_points": env_points} if env_points else {}), **(sensors or {})}
    return _hemidiff(label, "--policy.experts=" + json.dumps([expert]), sensors=sensors)


def _env_cropped(label: str, env_points: int, **sensors) -> Variant:
    """An xyz point-cloud expert on the env's cloud cropped above the table BEFORE its farthest-point sampling to
    `env_points` (DP3's order: every point on the scene above the table), read whole; `sensors`: other changes."""
    return _pointcloud(label, env_points, {"workspace_box": ABOVE_TABLE, **sensors}, point_channels="xyz")


def _dp3(label: str, **fields) -> Variant:
    """The DP3-scale point-cloud expert (the env's 1,024 points, cropped above the table, 512 kept by farthest-point
    sampling, xyz only), with `fields` changed."""
    return _pointcloud(label, 1024, **{"point_channels": "xyz", "workspace_box": ABOVE_TABLE, "num_points": 512,
                                       **fields})


VARIANTS: dict[str, Variant] = {
    "diffusion": Variant("LeRobot diffusion, RGB (the reference)", "diffusion"),
    "diffusion_wrists": Variant("LeRobot diffusion, RGB from the top and both wrist cameras", "diffusion",
                                sensors={"cameras": list(CAMERAS)}),
    "hemidiff_rgb": _hemidiff("HemiDiff, one RGB expert trained alone"),
    "hemidiff_rgb_no_ema": _hemidiff("HemiDiff RGB expert, no EMA", "--policy.use_ema=false"),
    "pointcloud_all_128": _pointcloud("point cloud: xyz + rgb, the env's 128 points (the protocol's expert)"),
    "pointcloud_xyz_128": _pointcloud("point cloud: xyz, the env's 128 points", point_channels="xyz"),
    "pointcloud_xyz_512_crop_128": _pointcloud("point cloud: xyz, 512 points cropped above the table, 128 kept", 512,
                                               point_channels="xyz", workspace_box=ABOVE_TABLE, num_points=128),
    "pointcloud_dp3": _dp3("point cloud (DP3 scale): xyz, 1,024 points cropped above the table, 512 kept"),
    "pointcloud_dp3_table": _dp3("point cloud (DP3 scale) without the crop: the table top kept",
                                 workspace_box=None),
    "pointcloud_dp3_rgb": _dp3("point cloud (DP3 scale) with colour: xyz + rgb", point_channels="all"),
    "pointcloud_dp3_augmented": _dp3("point cloud (DP3 scale) with augmentation (2 mm jitter, 10% dropout)",
                                     **POINT_AUGMENTATION),
    "pointcloud_env_crop_128": _env_cropped("point cloud: xyz, the env's 128 points sampled above the table", 128),
    "pointcloud_env_crop_512_96x128": _env_cropped(
        "point cloud: xyz, the env's 512 points sampled above the table, from 96x128 depth", 512, image_size=[96, 128]),
    "pointcloud_env_crop_512_wrists": replace(_env_cropped(
        "point cloud: xyz, the env's 512 points sampled above the table, fused from the top and both wrist cameras",
        512, cameras=list(CAMERAS)), same_sensors_reference="diffusion_wrists"),
    "hemidiff_rgb_lerobot_optim": _hemidiff("HemiDiff RGB expert, no EMA, LeRobot diffusion's Adam and LR schedule",
                                            "--policy.use_ema=false", *LEROBOT_DIFFUSION_OPTIMIZER,
                                            *LEROBOT_NORMALIZATION),
}
"""Variant name -> definition, in table order; the first is the reference every other is paired with."""
REFERENCE = next(iter(VARIANTS))


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--protocol", default="cpu", help="a protocol name (benchmarks/protocols) or JSON path")
    parser.add_argument("--variants", nargs="+", choices=list(VARIANTS), default=["diffusion", "hemidiff_rgb"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2], help="training seeds (`--seed`)")
    parser.add_argument("--perturbations", nargs="*", default=[],
                        help="names of the protocol's robustness perturbations to evaluate every cell under too")
    parser.add_argument("--jobs", type=int, default=1, help="trainings and evaluations run at once")
    parser.add_argument("--report-only", action="store_true", help="rebuild parity.md from parity.json, run nothing")
    parser.add_argument("--workdir", type=Path, help="datasets, checkpoints, logs (default runs/reproduce/<protocol>)")
    parser.add_argument("--results", type=Path, help="results folder (default benchmarks/results/reproduce/<protocol>)")
    return parser.parse_args(argv)


def setting(protocol: dict, results: Path) -> tuple[str, dict]:
    """The protocol's first task and its calibrated setting (difficulty, demos, steps), else the protocol default."""
    task = protocol["tasks"][0]
    calibration = results / "calibration.json"
    chosen = json.loads(calibration.read_text())["chosen"] if calibration.exists() else {}
    if task in chosen:
        return task, {k: chosen[task][k] for k in ("difficulty", "demos", "steps")}
    return task, {"difficulty": protocol["difficulty"], "demos": protocol["demos"], "steps": protocol["steps"]}


def train_flags(protocol: dict, variant: Variant, seed: int, demos: int) -> list[str]:
    """lerobot-train flags of a variant: the runner's flags for its policy type (LeRobot diffusion reads the state
    and the protocol's cameras), the variant's own, the seed and the demos used."""
    base = "diffusion" if variant.policy_type == "diffusion" else "hemidiff"
    flags = cells.policy_flags(protocol, base, 0) if base == "diffusion" else [
        f"--config_path={cells.config_path(protocol, 'hemidiff')}"
    ]
    own = [f.replace("{experts}", rgb_expert(protocol)) for f in variant.flags]
    return [*flags, *own, f"--seed={seed}", f"--dataset.episodes=[{','.join(map(str, range(demos)))}]"]


SENSOR_FIELDS = {
    "num_points": lambda n: f"{n}points",
    "workspace_box": lambda box: "above_table" if box == ABOVE_TABLE else "box_" + "_".join(map("{:g}".format,
                                                                                                sum(box, []))),
    "image_size": lambda size: "x".join(map(str, size)),
    "cameras": "+".join,
}
"""The protocol's sensor fields a variant may change, each with its part of the variant's dataset name."""


def with_sensors(protocol: dict, sensors: dict) -> dict:
    """The protocol with its `sensors` fields changed by `sensors` (unchanged, the same object, when empty)."""
    unknown = set(sensors) - set(SENSOR_FIELDS)
    if unknown:
        raise ValueError(f"a variant may change the sensor fields {sorted(SENSOR_FIELDS)}, not {sorted(unknown)}")
    return {**protocol, "sensors": {**protocol["sensors"], **sensors}} if sensors else protocol


def dataset_name(task: str, s: dict, sensors: dict) -> str | None:
    """The demos' folder name under the sensor changes `sensors` (None when there are none: the runner's shared
    dataset)."""
    parts = [SENSOR_FIELDS[k](sensors[k]) for k in SENSOR_FIELDS if k in sensors]
    return "_".join([f"{task}_{s['difficulty']}", *parts]) if parts else None


def cell_dir(work: Path, name: str, seed: int, task: str, s: dict) -> Path:
    """Where variant `name` is trained with training seed `seed` on `task`'s setting `s`."""
    return work / "parity" / f"{name}__seed{seed}__{task}__{s['difficulty']}_{s['demos']}demos_{s['steps']}steps"


def run_cell(work: Path, protocol: dict, name: str, seed: int, task: str, s: dict, perturbations=(),
             done: dict | None = None) -> dict:
    """Train (resuming) and evaluate one (variant, seed), nominally and under each of `perturbations` (names of the
    protocol's robustness perturbations); its per-episode outcomes, times and provenance. `done`: the cell's earlier
    record, whose evaluations on the same setting are kept."""
    variant = VARIANTS[name]
    span = records.Span()
    protocol = with_sensors(protocol, variant.sensors)
    data = cells.demos(work, protocol, task, s["difficulty"], s["demos"], name=dataset_name(task, s, variant.sensors))
    out = cell_dir(work, name, seed, task, s)
    checkpoint, seconds = cells.lerobot_train(
        work, protocol, out, s["steps"], train_flags(protocol, variant, seed, s["demos"]), data
    )

    def evaluate(perturbation: str | None) -> dict:
        return cells.run_eval(
            work, protocol, task, checkpoint, s["difficulty"], protocol["eval"]["episodes"],
            label=f"parity_{name}_seed{seed}", flags=list(variant.eval_flags),
            modalities=("rgb",) if variant.policy_type == "diffusion" else tuple(protocol["sensors"]["modalities"]),
            perturbation=perturbation,
        )

    cell = done if done and done.get("setting") == s else None
    if cell is None:
        cell = {**evaluate(None), "train_seconds": seconds, "setting": s, "task": task, **span.finish()}
    for perturbation in perturbations:
        if perturbation not in cell.get("perturbed", {}):
            cell.setdefault("perturbed", {})[perturbation] = evaluate(perturbation)
    return cell


def missing(cell: dict | None, s: dict, perturbations) -> bool:
    """Whether a (variant, seed) cell lacks its training on setting `s` or one of `perturbations`' evaluations."""
    return cell is None or cell.get("setting") != s or any(p not in cell.get("perturbed", {}) for p in perturbations)


def perturbed_lines(cells_: dict, seeds: list[int]) -> list[str]:
    """Each variant under each perturbation its cells were evaluated on, beside its own nominal success on the same
    training and evaluation seeds (exact McNemar, pooled over seeds)."""
    rows = []
    for name, per_seed in cells_.items():
        for perturbation in sorted({p for c in per_seed.values() for p in c.get("perturbed", {})}):
            counts, nominal, perturbed = [], [], []
            for seed in seeds:
                c = per_seed.get(str(seed))
                if c is None or perturbation not in c.get("perturbed", {}):
                    counts.append("-")
                    continue
                p = c["perturbed"][perturbation]
                counts.append(f"{p['successes']}/{p['n']} (nominal {c['successes']}/{c['n']})")
                nominal += c["per_episode"]
                perturbed += p["per_episode"]
            t = mcnemar_exact(perturbed, nominal)
            pooled = (f"{sum(perturbed)} vs {sum(nominal)} of {len(nominal)}: {t['a_only']} / {t['b_only']}, "
                      f"p={t['p_value']:.2g}")
            rows.append(f"| {label_of(name)} | {perturbation} | " + " | ".join(counts)
                        + f" | {pooled} |")
    if not rows:
        return []
    return ["", "Under the protocol's perturbations, against the same checkpoint's nominal success (exact McNemar: "
            "episodes solved only perturbed / only nominal, p; pooled over seeds). No training saw these "
            "perturbations.", "",
            "| variant | perturbation | " + " | ".join(f"seed {s}" for s in seeds) + " | pooled |",
            "|---|---|" + "---|" * (len(seeds) + 1), *rows]


def label_of(name: str) -> str:
    """A variant's row label (its name when the ledger holds a variant no longer defined)."""
    return VARIANTS[name].label if name in VARIANTS else name


def paired(cells: dict, reference: dict, seeds: list[int]) -> list[str]:
    """A variant's cells paired with a reference's on each training seed, then pooled over the seeds both have
    (exact McNemar: episodes only the variant solves / only the reference solves, p); '-' where one is missing."""
    row, a_all, b_all = [], [], []
    for s in seeds:
        a, b = cells.get(str(s)), reference.get(str(s))
        if a is None or b is None:
            row.append("-")
            continue
        t = mcnemar_exact(a["per_episode"], b["per_episode"])
        row.append(f"{t['a_only']} / {t['b_only']}, p={t['p_value']:.2g}")
        a_all += a["per_episode"]
        b_all += b["per_episode"]
    if not a_all:
        return [*row, "-"]
    t = mcnemar_exact(a_all, b_all)
    return [*row, f"{sum(a_all)} vs {sum(b_all)} of {len(a_all)}: {t['a_only']} / {t['b_only']}, p={t['p_value']:.2g}"]


def markdown(ledger: dict) -> str:
    """The parity report: success per variant and seed, the spread over seeds, and each variant paired with the
    reference on the same training seed and evaluation seeds."""
    cells_ = ledger["cells"]
    seeds = sorted({int(k) for v in cells_.values() for k in v})
    lines = [
        "# Expert parity: HemiDiff's single experts against LeRobot diffusion-RGB",
        "",
        f"Protocol `{ledger['protocol']}`, {ledger.get('task')} {ledger.get('setting')}; every variant on the same "
        f"demos, steps and batch, the RGB ones with the same random crop "
        f"({ledger.get('crop_shape', 'that of the protocol LeRobot diffusion config')}); evaluated on the protocol's "
        "fixed seeds. Generated from "
        "parity.json (`python -m benchmarks.reproduce.parity --report-only`).",
        "",
        "| variant | " + " | ".join(f"seed {s}" for s in seeds) + " | mean | min-max |",
        "|---|" + "---|" * (len(seeds) + 2),
    ]
    for name, per_seed in cells_.items():
        counts = [per_seed[str(s)]["successes"] if str(s) in per_seed else None for s in seeds]
        done = [c for c in counts if c is not None]
        n = next(iter(per_seed.values()))["n"]
        mean = f"{sum(done) / len(done) / n:.0%}" if done else "-"
        spread = f"{min(done)}-{max(done)}/{n}" if done else "-"
        lines.append(f"| {label_of(name)} | " + " | ".join("-" if c is None else f"{c}/{n}" for c in counts)
                     + f" | {mean} | {spread} |")
    lines += ["", f"Paired with `{REFERENCE}` on the same training seed (exact McNemar: episodes only the variant "
              "solves / only the reference solves, p); pooled = every seed's episodes together.", "",
              "| variant | " + " | ".join(f"seed {s}" for s in seeds) + " | pooled |",
              "|---|" + "---|" * (len(seeds) + 1)]
    for name, per_seed in cells_.items():
        if name != REFERENCE:
            row = paired(per_seed, cells_.get(REFERENCE, {}), seeds)
            lines.append(f"| {label_of(name)} | " + " | ".join(row) + " |")
    own = [(name, VARIANTS[name].same_sensors_reference) for name in cells_
           if name in VARIANTS and VARIANTS[name].same_sensors_reference in cells_]
    if own:
        lines += ["", "Paired with LeRobot diffusion-RGB on the variant's own cameras, in the same way:", "",
                  "| variant | reference | " + " | ".join(f"seed {s}" for s in seeds) + " | pooled |",
                  "|---|---|" + "---|" * (len(seeds) + 1)]
        lines += [f"| {label_of(name)} | {label_of(ref)} | " + " | ".join(paired(cells_[name], cells_[ref], seeds))
                  + " |" for name, ref in own]
    lines += perturbed_lines(cells_, seeds)
    lines += ["", "Between training seeds of one variant, on the same evaluation seeds:", ""]
    for name, per_seed in cells_.items():
        done = sorted(per_seed, key=int)
        pairs = [(x, y) for i, x in enumerate(done) for y in done[i + 1:]]
        tests = [f"seed {x} vs {y}: {t['a_only']} / {t['b_only']}, p={t['p_value']:.2g}" for x, y in pairs
                 for t in [mcnemar_exact(per_seed[x]["per_episode"], per_seed[y]["per_episode"])]]
        if tests:
            lines.append(f"- {name}: " + "; ".join(tests))
    commits = sorted({c.get("git_commit") or "?" for v in cells_.values() for c in v.values()})
    lines += ["", f"Cells trained and evaluated at commits {', '.join(commits)} (each cell's commit, start and end "
              "time and load average are in parity.json)."]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    run = provenance.start("reproduce.parity", argv or [])
    os.environ.setdefault("MUJOCO_GL", "egl")
    if args.jobs > 1:
        os.environ.setdefault("OMP_NUM_THREADS", str(max(1, (os.cpu_count() or 1) // args.jobs)))
    path = (cells.ROOT / "benchmarks" / "protocols" / f"{args.protocol}.json" if "/" not in args.protocol
            else Path(args.protocol))
    protocol, name = json.loads(path.read_text()), path.stem
    out = args.results or cells.ROOT / "benchmarks" / "results" / "reproduce" / name
    work = (args.workdir or Path("runs/reproduce") / name).resolve()
    ledger_path = out / "parity.json"
    ledger = json.loads(ledger_path.read_text()) if ledger_path.exists() else {"protocol": name, "cells": {}}
    if args.report_only:
        (out / "parity.md").write_text(markdown(ledger))
        return
    task, s = setting(protocol, out)
    ledger.update(task=task, setting=s, crop_shape=diffusion_crop(protocol))
    lock = threading.Lock()

    def save(message: str) -> None:
        with lock:
            ledger["provenance"] = run.finish()
            ordered = {k: ledger["cells"][k] for k in VARIANTS if k in ledger["cells"]}
            ledger["cells"] = ordered | {k: v for k, v in ledger["cells"].items() if k not in ordered}
            out.mkdir(parents=True, exist_ok=True)
            ledger_path.write_text(json.dumps(ledger, indent=2) + "\n")
            (out / "parity.md").write_text(markdown(ledger))
            print(f"parity: {message}", flush=True)

    todo = [(v, seed) for seed in args.seeds for v in args.variants
            if missing(ledger["cells"].get(v, {}).get(str(seed)), s, args.perturbations)]
    # every dataset once, before the cells run in parallel (two recordings of one dataset would write the same files)
    datasets = {dataset_name(task, s, sensors): sensors for sensors in [{}, *(VARIANTS[v].sensors for v, _ in todo)]}
    for folder, sensors in datasets.items():
        cells.demos(work, with_sensors(protocol, sensors), task, s["difficulty"], s["demos"], name=folder)

    def complete(v: str, seed: int) -> None:
        try:
            result = run_cell(work, protocol, v, seed, task, s, args.perturbations,
                              ledger["cells"].get(v, {}).get(str(seed)))
        except RuntimeError as err:
            print(f"parity: {v} seed {seed} FAILED: {err}", flush=True)
            return
        with lock:
            ledger["cells"].setdefault(v, {})[str(seed)] = result
        save(f"{v} seed {seed}: {result['successes']}/{result['n']}")

    with ThreadPoolExecutor(max(1, args.jobs)) as pool:
        list(pool.map(lambda c: complete(*c), todo))
    save("report regenerated")


if __name__ == "__main__":
    main()
