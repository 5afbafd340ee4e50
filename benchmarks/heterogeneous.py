"""Heterogeneous data (paper Section IV-D analog) on gym_bimanual/OccludedRetrieve-v0: an RGB expert trained on N
demos and a tactile expert on N/7 other demos (recorded with RGB and tactile), composed and router-trained on those
N/7 paired demos, versus Feature Concat trained on the N/7 paired demos. Success and stages reached (`info["stage"]`).

    .venv/bin/python benchmarks/heterogeneous.py --small --workdir /tmp/hetero   # CPU-sized protocol
    .venv/bin/python benchmarks/heterogeneous.py --workdir runs/hetero           # full protocol (GPU)
    .venv/bin/python benchmarks/heterogeneous.py --budget 4 --workdir /tmp/hb    # what the full protocol costs here

``--budget K`` runs every step of the protocol on this machine's CPU with 7 RGB demos, K training steps per job and
one evaluation episode per policy, and projects the protocol's wall time from the measured rates (demo seconds per
episode, seconds per training step from lerobot-train's own `updt_s` + `data_s`, evaluation seconds per episode)
into benchmarks/results/heterogeneous_budget.json and .md.

Resumable: every step (demos, stats sharing, each training run, each evaluation) is skipped when its output exists;
results go to benchmarks/results/heterogeneous[_small].json and .md. Every step is a real CLI run: hemidiff-demos,
hemidiff-compose --share-stats, lerobot-train (one job per expert, independent), hemidiff-compose, lerobot-train
--policy.path=... --policy.train_router_only=true; evaluation rolls out the policy in the environment itself because
lerobot-eval reports success but not stages.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

TASK = "OccludedRetrieve-v0"
BIN = Path(sys.executable).parent
RESULTS = Path(__file__).parent / "results"

PROTOCOLS = {
    "full": dict(n=70, device="cuda", cameras=["top", "left_wrist", "right_wrist"], image_size=[96, 128], steps=20000, batch=64,
                 eval_episodes=50, workers=8, policy=["--policy.down_dims=[128,256,512]", "--policy.horizon=16",
                                           "--policy.n_action_steps=8", "--policy.num_train_timesteps=100",
                                           "--policy.num_inference_steps=100"]),
    "small": dict(n=14, device="cpu", cameras=["top", "right_wrist"], image_size=[48, 64], steps=300, batch=16,
                  eval_episodes=5, workers=0, policy=["--policy.down_dims=[32,64]", "--policy.horizon=8",
                                           "--policy.n_action_steps=4", "--policy.num_train_timesteps=20",
                                           "--policy.scheduler_warmup_steps=50"]),
}
"""N (RGB demos; the tactile/paired set has N // 7), device, cameras, image size, steps, batch, eval episodes,
loader workers, policy flags."""

EVAL_SEED = 100_000
"""Evaluation episodes use seeds EVAL_SEED + k, disjoint from every demo seed."""


def run(cmd: list, log: Path) -> None:
    """Run a CLI, its output in `log`; raise with the log's tail on failure. Its wall time goes to seconds.json."""
    log.parent.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    with open(log, "w") as f:
        code = subprocess.run([str(c) for c in cmd], stdout=f, stderr=subprocess.STDOUT, check=False).returncode
    if code:
        raise RuntimeError(f"{cmd[0]} failed ({code}); see {log}:\n" + log.read_text()[-2000:])
    record_seconds(log.parent.parent, log.stem, time.perf_counter() - start)


def record_seconds(work: Path, step: str, seconds: float) -> dict:
    """Add one step's wall time to work/seconds.json (kept across resumed runs); returns all recorded times."""
    path = work / "seconds.json"
    times = json.loads(path.read_text()) if path.exists() else {}
    times[step] = round(seconds, 1)
    path.write_text(json.dumps(times, indent=2))
    return times


def demos(work: Path, name: str, episodes: int, modalities: list[str], seed: int, p: dict) -> Path:
    root = work / "data" / name
    if not (root / "meta" / "info.json").exists() or _episodes(root) < episodes:
        run([sys.executable, "-m", "lerobot_hemidiff.cli.demos", "--task", TASK, "--episodes", episodes, "--root",
             root, "--repo-id", f"local/{name}", "--modalities", *modalities, "--cameras", *p["cameras"],
             "--image-size", *p["image_size"], "--seed", seed], work / "logs" / f"demos_{name}.log")
    return root


def _episodes(root: Path) -> int:
    return json.loads((root / "meta" / "info.json").read_text())["total_episodes"]


def train(work: Path, name: str, args: list[str], p: dict) -> Path:
    """One lerobot-train job (independent of the others); returns its final pretrained_model directory."""
    out = work / "train" / name
    checkpoint = out / "checkpoints" / "last" / "pretrained_model"
    if not checkpoint.exists():
        run([BIN / "lerobot-train", *args, "--policy.push_to_hub=false", f"--policy.device={p['device']}",
             f"--steps={p['steps']}",
             f"--batch_size={p['batch']}", f"--save_freq={p['steps']}", f"--log_freq={min(50, max(1, p['steps'] // 2))}",
             f"--num_workers={p['workers']}",
             "--wandb.enable=false", f"--output_dir={out}"], work / "logs" / f"train_{name}.log")
    return checkpoint


def evaluate(checkpoint: Path, episodes: int, p: dict) -> dict:
    """Roll out `episodes` episodes with RGB and tactile observed; success rate and per-stage reach rates."""
    import gym_bimanual  # noqa: F401  (registers the tasks)
    import gymnasium as gym
    import numpy as np
    import torch
    from lerobot.envs.utils import preprocess_observation
    from lerobot.policies.factory import make_pre_post_processors

    from lerobot_hemidiff.modeling_hemidiff import HemiDiffPolicy

    policy = HemiDiffPolicy.from_pretrained(checkpoint).eval()
    pre, post = make_pre_post_processors(policy.config, pretrained_path=str(checkpoint))
    env = gym.make(f"gym_bimanual/{TASK}", modalities=("rgb", "tactile"), cameras=tuple(p["cameras"]),
                   image_size=tuple(p["image_size"]))
    stages, successes = [], []
    for k in range(episodes):
        obs, info = env.reset(seed=EVAL_SEED + k)
        policy.reset()
        best, done = 0, False
        while not done:
            batch = {key: ({c: v[None] for c, v in val.items()} if isinstance(val, dict) else val[None])
                     for key, val in obs.items()}
            with torch.no_grad():
                action = post(policy.select_action(pre(preprocess_observation(batch))))
            obs, _, terminated, truncated, info = env.step(action[0].numpy().astype(np.float32))
            best, done = max(best, int(info["stage"])), terminated or truncated
        stages.append(best)
        successes.append(bool(info["is_success"]))
    env.close()
    top = max(4, max(stages))
    return {"episodes": episodes, "success_rate": sum(successes) / episodes,
            "stage_reached_rate": {s: sum(b >= s for b in stages) / episodes for s in range(1, top + 1)},
            "max_stage_per_episode": stages}


def prepare(work: Path, p: dict) -> tuple[dict[str, Path], int, int]:
    """Demos, shared stats, the three independent trainings, composition and router training (each skipped when
    done); returns the evaluated policies' checkpoints and the RGB / paired demo counts."""
    n, n_paired = p["n"], max(2, p["n"] // 7)
    rgb_data = demos(work, "rgb", n, ["rgb"], 0, p)
    paired_data = demos(work, "paired", n_paired, ["rgb", "tactile"], 10_000, p)
    shared = work / "data" / "stats_shared"
    if not shared.exists():
        run([sys.executable, "-m", "lerobot_hemidiff.cli.compose", "--share-stats", rgb_data, paired_data],
            work / "logs" / "share_stats.log")
        shared.touch()

    def data(root: Path, name: str) -> list[str]:
        return [f"--dataset.repo_id=local/{name}", f"--dataset.root={root}", *p["policy"]]

    rgb = train(work, "rgb",
                ["--policy.type=hemidiff", "--policy.train_experts=[rgb]", *data(rgb_data, "rgb")], p)
    tactile = train(work, "tactile",
                    ["--policy.type=hemidiff", "--policy.train_experts=[tactile]", *data(paired_data, "paired")], p)
    concat = train(work, "concat",
                   ["--policy.type=hemidiff", "--policy.feature_concat=true", *data(paired_data, "paired")], p)
    composed = work / "composed"
    if not (composed / "model.safetensors").exists():
        run([sys.executable, "-m", "lerobot_hemidiff.cli.compose", "--expert", f"rgb={rgb}", "--expert",
             f"tactile={tactile}", "--reference-dataset", paired_data, "--out", composed], work / "logs" / "compose.log")
    router = train(work, "router",
                   [f"--policy.path={composed}", "--policy.train_router_only=true",
                    "--dataset.repo_id=local/paired", f"--dataset.root={paired_data}"], p)
    policies = {"rgb_expert_only": rgb, "hemidiff_composed_router": router, "feature_concat_paired": concat}
    return policies, n, n_paired


def evaluate_all(work: Path, p: dict, policies: dict[str, Path], results: dict, results_path: Path) -> None:
    """Evaluate every policy not yet in ``results["evaluation"]``, saving after each (resumable)."""
    results.setdefault("evaluation", {})
    for name, checkpoint in policies.items():
        if name not in results["evaluation"]:
            start = time.perf_counter()
            results["evaluation"][name] = evaluate(checkpoint, p["eval_episodes"], p)
            record_seconds(work, f"eval_{name}", time.perf_counter() - start)
            results_path.parent.mkdir(parents=True, exist_ok=True)
            results_path.write_text(json.dumps(results, indent=2))


def seconds_per_step(log: Path) -> float:
    """Wall seconds per training step in lerobot-train's last logged window (`updt_s` + `data_s`)."""
    lines = [line for line in log.read_text().splitlines() if "updt_s:" in line]
    if not lines:
        raise RuntimeError(f"{log} has no lerobot-train step log (updt_s/data_s)")
    fields = dict(item.split(":", 1) for item in lines[-1].split() if item.startswith(("updt_s:", "data_s:")))
    return float(fields["updt_s"]) + float(fields["data_s"])


def budget(label: str, steps: int, work: Path) -> dict:
    """Run the protocol at a measuring size on this CPU and project its full wall time from the rates."""
    full = PROTOCOLS[label]
    p = {**full, "n": 7, "device": "cpu", "steps": steps, "eval_episodes": 1,
         "workers": min(full["workers"], os.cpu_count() or 1)}
    policies, n, n_paired = prepare(work, p)
    results_path = RESULTS / "heterogeneous_budget.json"
    results = {"evaluation": {}}
    evaluate_all(work, p, policies, results, results_path)
    seconds = json.loads((work / "seconds.json").read_text())
    full_n, full_paired = full["n"], max(2, full["n"] // 7)
    rows = {
        "demos_rgb": {"measured_s_per_unit": seconds["demos_rgb"] / n, "unit": "episode", "units": full_n},
        "demos_paired": {"measured_s_per_unit": seconds["demos_paired"] / n_paired, "unit": "episode",
                         "units": full_paired},
        **{f"train_{name}": {"measured_s_per_unit": seconds_per_step(work / "logs" / f"train_{name}.log"),
                             "unit": "step", "units": full["steps"]} for name in ("rgb", "tactile", "concat", "router")},
        **{f"eval_{name}": {"measured_s_per_unit": seconds[f"eval_{name}"], "unit": "episode (failed: full length)",
                            "units": full["eval_episodes"]} for name in policies},
    }
    for row in rows.values():
        row["projected_hours"] = row["measured_s_per_unit"] * row["units"] / 3600
    result = {
        "protocol": label, "settings": full, "measured_with": {"steps": steps, "rgb_demos": n, "paired_demos": n_paired,
                                                                "workers": p["workers"]},
        "machine": f"{platform.machine()}, {os.cpu_count()} CPU cores, device cpu",
        "command": f"python benchmarks/heterogeneous.py {'--small ' if label == 'small' else ''}--budget {steps} "
                   "--workdir DIR",
        "rows": rows, "total_projected_hours": sum(r["projected_hours"] for r in rows.values()),
    }
    results_path.write_text(json.dumps(result, indent=2) + "\n")
    lines = [
        f"# What the {label} heterogeneous-data protocol costs on this machine", "",
        (f"Command: `{result['command']}`; {result['machine']}. Every step of the protocol ran at a measuring size "
         f"({n} RGB + {n_paired} paired demos, {steps} training steps per job with {p['workers']} loader workers, one "
         "evaluation episode per policy); the projection multiplies each measured rate by the protocol's count "
         "(evaluation: an episode that fails runs its full length, so this is an upper bound)."), "",
        "| step | measured s per unit | unit | units in the protocol | projected hours |", "|---|---|---|---|---|",
    ]
    lines += [f"| {name} | {r['measured_s_per_unit']:.2f} | {r['unit']} | {r['units']} | {r['projected_hours']:.2f} |"
              for name, r in rows.items()]
    lines += ["", f"Total: {result['total_projected_hours']:.1f} hours."]
    results_path.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return result


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--small", action="store_true", help="CPU-sized protocol (see PROTOCOLS['small'])")
    parser.add_argument("--workdir", type=Path, required=True, help="datasets, runs and logs (reused on rerun)")
    parser.add_argument("--budget", type=int, metavar="K", help="measure what the protocol costs on this CPU with K "
                        "training steps per job, and project its wall time (see the module doc)")
    args = parser.parse_args(argv)
    label = "small" if args.small else "full"
    if args.budget:
        budget(label, args.budget, args.workdir)
        return
    p, work = PROTOCOLS[label], args.workdir
    policies, n, n_paired = prepare(work, p)
    results_path = RESULTS / f"heterogeneous{'_small' if args.small else ''}.json"
    results = json.loads(results_path.read_text()) if results_path.exists() else {}
    results.update({"task": TASK, "protocol": label, "settings": dict(p), "rgb_demos": n,
                    "tactile_paired_demos": n_paired,
                    "machine": f"{platform.node()} ({platform.machine()}, device {p['device']})"})
    evaluate_all(work, p, policies, results, results_path)
    seconds = work / "seconds.json"
    results["seconds"] = json.loads(seconds.read_text()) if seconds.exists() else {}
    results_path.write_text(json.dumps(results, indent=2))
    results_path.with_suffix(".md").write_text(markdown(results))
    print(markdown(results))


def markdown(results: dict) -> str:
    rows = ["| policy | success | " + " | ".join(f"stage >= {s}" for s in range(1, 5)) + " |",
            "|---|---|" + "---|" * 4]
    for name, r in results["evaluation"].items():
        reach = r["stage_reached_rate"]
        rows.append(f"| {name} | {r['success_rate']:.2f} | "
                    + " | ".join(f"{reach.get(str(s), reach.get(s, 0)):.2f}" for s in range(1, 5)) + " |")
    return (f"# Heterogeneous data on {results['task']} ({results['protocol']} protocol)\n\n"
            f"RGB expert: {results['rgb_demos']} RGB demos; tactile expert, router and Feature Concat: "
            f"{results['tactile_paired_demos']} paired (RGB + tactile) demos; {results['settings']['eval_episodes']} "
            f"evaluation episodes each (seeds from {EVAL_SEED}). Machine: {results['machine']}. "
            f"Wall seconds per step (steps run by this script): {results.get('seconds', {})}.\n\n" + "\n".join(rows) + "\n")


if __name__ == "__main__":
    main()
