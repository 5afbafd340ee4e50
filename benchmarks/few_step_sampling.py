"""Few-step samplers on the main job's checkpoint: success on the same evaluation seeds as DDPM-100.

Run from the repository root after the main job (`bash scripts/quickstart.sh`, default workdir):

    MUJOCO_GL=egl .venv/bin/python -m benchmarks.few_step_sampling --workdir runs/quickstart
    MUJOCO_GL=egl .venv/bin/python -m benchmarks.few_step_sampling --workdir runs/quickstart --episodes 1 \
        --only unguided --evals /tmp/f/evals --results /tmp/f          # a tiny trial, apart from the real evaluations

Each row evaluates the quickstart's checkpoint with `lerobot-eval` exactly as the main job's stage 3 does (same env
settings and evaluation seeds, `hemidiff-quickstart`'s own command), with the row's `--policy.*` overrides: the
sampler (DDPM, DDIM or DPM-Solver++), its number of reverse steps (= network evaluations per chunk), and which
reverse steps the coordination guidance acts on. Resumable: a row whose `eval_info.json` exists under `--evals`
(default `<workdir>/sampling`) is read, not rerun. Writes the section `<prediction type>` of
`benchmarks/results/few_step_sampling/` (`results.json`, `report.md`). A main job trained with `hemidiff-quickstart
--prediction-type sample` is measured the same way.
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

from benchmarks import runner, schema
from lerobot_hemidiff.workflows import main_job

SUITE = "few_step_sampling"
TITLE = "Few-step sampling on main-job checkpoints"
COLUMNS = [
    schema.column("name", "sampler"), schema.column("steps", "network evaluations per chunk"),
    schema.column("successes", "success", "{successes}/{episodes}"),
    schema.column("differ", "diff vs DDPM-100"), schema.column("wall_s", "eval wall s"),
]
LAST_STEP, LAST_2, UNGUIDED = ("--policy.coordination_last_k_steps=1", "--policy.coordination_last_k_steps=2",
                              "--policy.coordination_lambda=0")
ROWS = {  # name: (sampler, reverse steps = network evaluations per chunk, extra lerobot-eval override)
    "DDPM-100": ("DDPM", 100, None),
    "DDIM-10, guidance on the last 10 reverse steps (all)": ("DDIM", 10, None),
    "DDIM-10, guidance on the last step": ("DDIM", 10, LAST_STEP),
    "DDIM-10, unguided": ("DDIM", 10, UNGUIDED),
    "DDIM-20, guidance on the last 2 steps": ("DDIM", 20, LAST_2),
    "DPM-Solver++ 10, guidance on the last step": ("DPMSolver", 10, LAST_STEP),
    "DPM-Solver++ 10, unguided": ("DPMSolver", 10, UNGUIDED),
    "DPM-Solver++ 20, guidance on the last 2 steps": ("DPMSolver", 20, LAST_2),
}


def evaluate(name: str, sampler: str, steps: int, overrides: list[str], args) -> dict:
    """One row: the main job's evaluation command with the row's sampler; cached in the row's folder."""
    job = main_job.MainJob(main_job.MainJobOptions(workdir=args.workdir, eval_episodes=args.episodes,
                                                   noise_scheduler=sampler, inference_steps=steps))
    flags = ["--noise-scheduler", sampler, "--inference-steps", str(steps)]  # hemidiff-quickstart's own flags
    out = (args.evals or args.workdir / "sampling").resolve() / "".join(c if c.isalnum() else "_" for c in name.lower())
    info_file, seconds_file = out / "eval_info.json", out / "wall_seconds.txt"
    if not info_file.exists():
        cmd = main_job.eval_command(job, job.checkpoint, out)
        done = runner.run([*cmd, *overrides], log=out.parent / f"{out.name}.log")
        seconds_file.write_text(f"{done.seconds:.1f}\n")
    metrics = json.loads(info_file.read_text())["per_task"][0]["metrics"]
    successes = [bool(s) for s in metrics["successes"]]
    return {"name": name, "flags": flags, "overrides": overrides, "episodes": len(successes),
            "successes": sum(successes), "per_episode": successes,
            "wall_s": float(seconds_file.read_text()) if seconds_file.exists() else None}


def section(rows: list[dict], prov: dict, settings: dict) -> dict:
    """The rows of one checkpoint; `steps` and `differ` (episodes whose outcome differs from DDPM-100's)."""
    base = next((row for row in rows if row["name"] == "DDPM-100"), rows[0])
    for row in rows:
        flags = row["flags"]
        row["steps"] = int(flags[flags.index("--inference-steps") + 1]) if "--inference-steps" in flags else 100
        row["differ"] = sum(a != b for a, b in zip(row["per_episode"], base["per_episode"], strict=True))
    return schema.section(
        settings["prediction_type"], f"prediction_type={settings['prediction_type']}", COLUMNS, rows,
        provenance=prov, settings=settings,
        description=f"Checkpoint: {settings['checkpoint']}. Every row: `lerobot-eval` as the main job runs it, "
        f"{rows[0]['episodes']} episodes on the same seeds; 'diff' counts episodes whose outcome differs from "
        "DDPM-100's.")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workdir", type=Path, default=Path("runs/quickstart"), help="a finished main job's workdir")
    parser.add_argument("--episodes", type=int, default=20, help="evaluation episodes per row (same seeds)")
    parser.add_argument("--only", default="", help="regex: evaluate only the rows whose name matches")
    parser.add_argument("--evals", type=Path, default=None,
                        help="folder of the per-row lerobot-eval outputs (default: <workdir>/sampling)")
    args, run = schema.start(parser, SUITE, argv)
    checkpoint = main_job.last_checkpoint(args.workdir / "train")
    prediction_type = json.loads((checkpoint / "config.json").read_text())["prediction_type"]
    rows = []
    for name, (sampler, steps, override) in ROWS.items():
        if re.search(args.only, name):
            rows.append(evaluate(name, sampler, steps, [override] if override else [], args))
            print(json.dumps({k: rows[-1][k] for k in ("name", "successes", "episodes", "wall_s")}), flush=True)
    settings = {"checkpoint": str(checkpoint), "prediction_type": prediction_type, "episodes": args.episodes}
    schema.merge(args.results, SUITE, TITLE, section(rows, run.finish(), settings))


if __name__ == "__main__":
    main()
