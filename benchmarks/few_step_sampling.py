"""Few-step samplers on the main job's checkpoint: success on the same evaluation seeds as DDPM-100.

Run from the repository root after the main job (`bash scripts/quickstart.sh`, default workdir):

    MUJOCO_GL=egl .venv/bin/python benchmarks/few_step_sampling.py --workdir runs/quickstart

Each row evaluates the quickstart's checkpoint with `lerobot-eval` exactly as the main job's stage 3 does (same env
settings and evaluation seeds, `hemidiff-quickstart`'s own command), with the row's `--policy.*` overrides: the
sampler (DDPM, DDIM or DPM-Solver++), its number of reverse steps (= network evaluations per chunk), and which
reverse steps the coordination guidance acts on. Resumable: a row whose `eval_info.json` exists is read, not rerun.
Writes `benchmarks/results/few_step_sampling_<prediction type>.json` and `.md` with the git commit and the load
average. A main job trained with `hemidiff-quickstart --prediction-type sample` is measured the same way.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from provenance import MACHINE, git_commit, write_results

from lerobot_hemidiff.cli import quickstart

RESULTS = Path(__file__).parent / "results"
ROWS = {
    # name: (quickstart evaluation flags, extra lerobot-eval overrides)
    "DDPM-100": (["--noise-scheduler", "DDPM", "--inference-steps", "100"], []),
    "DDIM-10, guidance on the last 10 reverse steps (all)": (["--noise-scheduler", "DDIM", "--inference-steps", "10"],
                                                            []),
    "DDIM-10, guidance on the last step": (["--noise-scheduler", "DDIM", "--inference-steps", "10"],
                                           ["--policy.coordination_last_k_steps=1"]),
    "DDIM-10, unguided": (["--noise-scheduler", "DDIM", "--inference-steps", "10"],
                          ["--policy.coordination_lambda=0"]),
    "DDIM-20, guidance on the last 2 steps": (["--noise-scheduler", "DDIM", "--inference-steps", "20"],
                                              ["--policy.coordination_last_k_steps=2"]),
    "DPM-Solver++ 10, guidance on the last step": (["--noise-scheduler", "DPMSolver", "--inference-steps", "10"],
                                                   ["--policy.coordination_last_k_steps=1"]),
    "DPM-Solver++ 10, unguided": (["--noise-scheduler", "DPMSolver", "--inference-steps", "10"],
                                  ["--policy.coordination_lambda=0"]),
    "DPM-Solver++ 20, guidance on the last 2 steps": (["--noise-scheduler", "DPMSolver", "--inference-steps", "20"],
                                                      ["--policy.coordination_last_k_steps=2"]),
}


def evaluate(name: str, flags: list[str], overrides: list[str], args) -> dict:
    """One row: the quickstart's evaluation command with the row's flags; cached in the row's folder."""
    qs = quickstart.parse_args(["--workdir", str(args.workdir), "--eval-episodes", str(args.episodes), *flags])
    checkpoint = args.workdir.resolve() / "train" / "checkpoints" / "last" / "pretrained_model"
    out = args.workdir.resolve() / "sampling" / "".join(c if c.isalnum() else "_" for c in name.lower())
    info_file, seconds_file = out / "eval_info.json", out / "wall_seconds.txt"
    if not info_file.exists():
        cmd = [str(c) for c in quickstart.eval_command(qs, checkpoint, out, quickstart.sensor_modalities(qs))]
        start = time.monotonic()
        subprocess.run([*cmd, *overrides], check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        seconds_file.write_text(f"{time.monotonic() - start:.1f}\n")
    metrics = json.loads(info_file.read_text())["per_task"][0]["metrics"]
    successes = [bool(s) for s in metrics["successes"]]
    return {"name": name, "flags": flags, "overrides": overrides, "episodes": len(successes),
            "successes": sum(successes), "per_episode": successes,
            "wall_s": float(seconds_file.read_text()) if seconds_file.exists() else None}


def markdown(result: dict) -> str:
    base = result["rows"][0]
    lines = [
        f"# Few-step sampling on a main-job checkpoint (prediction_type={result['prediction_type']})", "",
        f"Command: `{result['command']}` at commit {result['git_commit']}; {result['machine']}; load average "
        f"{result['load_average_before'][0]:.1f} before, {result['load_average_after'][0]:.1f} after. Checkpoint: "
        f"{result['checkpoint']}. Every row: `lerobot-eval` as the main job runs it, {base['episodes']} episodes on "
        "the same seeds; 'diff' counts episodes whose outcome differs from the first row's.", "",
        "| sampler | network evaluations per chunk | success | diff vs DDPM-100 | eval wall s |", "|---|---|---|---|---|",
    ]
    for row in result["rows"]:
        steps = row["flags"][row["flags"].index("--inference-steps") + 1] if "--inference-steps" in row["flags"] else 100
        differ = sum(a != b for a, b in zip(row["per_episode"], base["per_episode"], strict=True))
        lines.append(f"| {row['name']} | {steps} | {row['successes']}/{row['episodes']} | {differ} | "
                     f"{row['wall_s'] if row['wall_s'] is not None else '-'} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workdir", type=Path, default=Path("runs/quickstart"), help="a finished main job's workdir")
    parser.add_argument("--episodes", type=int, default=20, help="evaluation episodes per row (same seeds)")
    parser.add_argument("--out", type=Path, default=None,
                        help="results path without suffix (default: results/few_step_sampling_<prediction type>)")
    args = parser.parse_args(argv)
    load_before = os.getloadavg()
    commit = git_commit()
    checkpoint = args.workdir / "train" / "checkpoints" / "last" / "pretrained_model"
    prediction_type = json.loads((checkpoint / "config.json").read_text())["prediction_type"]
    args.out = args.out or RESULTS / f"few_step_sampling_{prediction_type}"
    rows = []
    for name, (flags, overrides) in ROWS.items():
        rows.append(evaluate(name, flags, overrides, args))
        print(json.dumps({k: rows[-1][k] for k in ("name", "successes", "episodes", "wall_s")}), flush=True)
    result = {
        "command": "python benchmarks/few_step_sampling.py " + " ".join(argv or sys.argv[1:]), "git_commit": commit,
        "machine": MACHINE, "load_average_before": load_before, "load_average_after": os.getloadavg(),
        "checkpoint": str(checkpoint), "prediction_type": prediction_type, "rows": rows,
    }
    write_results(args.out, result, markdown)


if __name__ == "__main__":
    main()
