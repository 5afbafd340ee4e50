"""Record one measured run of the main job (`hemidiff-quickstart`) into benchmarks/results/quickstart/.

    .venv/bin/hemidiff-quickstart --workdir W [options] 2>&1 | tee W.log
    .venv/bin/python -m benchmarks.quickstart_record --log W.log --workdir W --label "..." [--eval-dir W/eval_X]
    .venv/bin/python -m benchmarks.quickstart_record --log B.log --workdir W --label "blind" --eval-dir B \
        --checkpoint <a baseline's checkpoint>   # another policy evaluated on the main job's seeds
    .venv/bin/python -m benchmarks.quickstart_record --log W.log --workdir W --label trial --results /tmp/q  # a trial

Reads the stage times from the quickstart's own output (``=== <stage> done in N s``), the demos' summary line, the
training settings from the checkpoint's ``train_config.json`` and the per-episode results from lerobot-eval's
``eval_info.json``. Runs are kept in order under the same label (a rerun replaces its entry); the Markdown lists
every run, newest last. Each run records the commit of the checkout at the time it was recorded.
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

from benchmarks import provenance, schema
from lerobot_hemidiff.workflows.main_job import MainJob, MainJobOptions

SUITE = "quickstart"
TITLE = "Main job (`bash scripts/quickstart.sh`): measured runs"
COLUMNS = [
    schema.column("label", "run"), schema.column("stages", "demos / train / eval (s)"),
    schema.column("steps_x_batch", "steps x batch"), schema.column("experts", fmt="{train[modalities]}"),
    schema.column("eval_as", "eval"), schema.column("success", "success", "{success_count}/{episodes}"),
    schema.column("max_rewards_text", "max staged reward per episode"),
]
REWARD_MEANING = (
    "max staged reward per episode, (stage + progress) / 4 for LiftTray: >= 0.25 both handles grasped, >= 0.5 half "
    "lifted, 0.75 full height and level (success also needs it held for hold_steps control steps)"
)


def stage_seconds(log: str) -> dict[str, int]:
    # a log numbers its stages k/3, k/4 (4: the router trace) or k/5 (4: the corrupted-camera evaluation, 5: the
    # router trace); only the CLI stages print a time
    names = {"1": "demos", "2": "train", "3": "eval", "4": "eval_perturbed"}
    found = re.findall(r"=== ([1-4])/[345] .*? done in (\d+) s", log)
    return {names[n]: int(s) for n, s in found}


def record(args: argparse.Namespace) -> dict:
    log = Path(args.log).read_text(errors="replace")
    job = MainJob(MainJobOptions(workdir=Path(args.workdir)))
    eval_dir = Path(args.eval_dir) if args.eval_dir else job.eval_dir
    metrics = json.loads((eval_dir / "eval_info.json").read_text())["per_task"][0]["metrics"]
    checkpoint = Path(args.checkpoint) if args.checkpoint else job.checkpoint
    train_config = json.loads((checkpoint / "train_config.json").read_text())
    policy = train_config["policy"]
    demos = [json.loads(line) for line in log.splitlines() if line.startswith('{"task"')]
    command = next((line[2:] for line in log.splitlines() if line.startswith("$ ") and "lerobot-eval" in line), "")
    return {
        "label": args.label,
        "machine": provenance.MACHINE,
        "recorded_at_commit": provenance.git_commit(),
        "stage_seconds": stage_seconds(log),
        "demos": demos[-1] if demos else None,
        "train": {
            "steps": train_config["steps"], "batch_size": train_config["batch_size"],
            "num_workers": train_config["num_workers"], "modalities": policy.get("modalities"),
            "down_dims": policy.get("down_dims"), "coordination_lambda": policy.get("coordination_lambda"),
        },
        "eval_command": command,
        "eval_overrides": args.eval_overrides,
        "episodes": len(metrics["successes"]),
        "successes": metrics["successes"],
        "success_rate": sum(metrics["successes"]) / len(metrics["successes"]),
        "max_rewards": [round(r, 3) for r in metrics["max_rewards"]],
        "note": args.note,
    }


def section(runs: list[dict], prov: dict) -> dict:
    for run in runs:
        t, train = run["stage_seconds"], run["train"]
        run["stages"] = f"{t.get('demos', '-')} / {t.get('train', '-')} / {t.get('eval', '-')}"
        run["steps_x_batch"] = f"{train['steps']} x {train['batch_size']}"
        run["eval_as"] = run["eval_overrides"] or "as trained"
        run["success_count"] = sum(run["successes"])
        run["max_rewards_text"] = ", ".join(f"{r:.2f}" for r in run["max_rewards"])
    return schema.section(
        "runs", "Measured runs, oldest first", COLUMNS, runs, provenance=prov,
        description="Each run: `hemidiff-quickstart` (scripted demos -> `lerobot-train --policy.type=hemidiff` -> "
        "`lerobot-eval --env.type=bimanual`), recorded by `benchmarks/quickstart_record.py`. " + REWARD_MEANING + ".",
        notes=[f"**{run['label']}**: {run['note']}" for run in runs if run.get("note")])


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for flag, meaning in (("--log", "the quickstart's captured output"), ("--workdir", "the quickstart's --workdir"),
                          ("--label", "name of this run in the table")):
        parser.add_argument(flag, required=True, help=meaning)
    parser.add_argument("--eval-dir", default=None, help="another lerobot-eval output of the same checkpoint")
    parser.add_argument("--checkpoint", default=None, help="the checkpoint that evaluation ran (default: the "
                        "quickstart's own), e.g. a baseline evaluated on the main job's seeds")
    parser.add_argument("--eval-overrides", default="", help="what that evaluation changed, e.g. lambda 0")
    parser.add_argument("--note", default="", help="one line on the run (machine load, what was learnt)")
    args, run = schema.start(parser, SUITE, argv, module="quickstart_record")
    path = args.results / "results.json"
    runs = schema.get_section(schema.load(path), "runs")["rows"] if path.exists() else []
    entry = record(args)
    runs = [r for r in runs if r["label"] != entry["label"]] + [entry]
    schema.merge(args.results, SUITE, TITLE, section(runs, run.finish()))


if __name__ == "__main__":
    main()
