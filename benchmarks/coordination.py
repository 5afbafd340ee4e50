"""Coordination energy expert: FK cost, guidance on a synthetic model, and trained policies vs coordination_lambda.

Run from the repository root (each stage is resumable; results merge into one file):

    .venv/bin/python benchmarks/coordination.py fk          # FK, FK+backward, one guide step: batch 64 x horizon 16
    .venv/bin/python benchmarks/coordination.py synthetic   # guided vs unguided sampling with a zero-noise model
    .venv/bin/python benchmarks/coordination.py policy      # LiftTray + Handover: demos -> lerobot-train -> eval per lambda

Writes ``benchmarks/results/coordination.json`` and ``.md``. The ``policy`` stage records scripted demos with
``hemidiff-demos``, trains one HemiDiff per task with ``lerobot-train --policy.type=hemidiff`` (skipped when the
checkpoint exists), then evaluates the same checkpoint for every ``coordination_lambda`` through LeRobot's own
evaluation rollout on ``--env.type=bimanual``, recording success, the mean executed relative TCP pose error
against the demonstrations' time-indexed reference (from their ``observation.state``, window 5), and the time per
action chunk (the extra cost of guidance is the difference to lambda = 0). Each evaluation episode seeds torch
with its environment seed, so every lambda starts from the same diffusion noise. ``--last-k-steps k`` guides only
the last k reverse steps (the policy's default is 10; this script's default guides every step, the paper's scheme).
A finished (task, lambda, guided steps) entry is not recomputed.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch

from lerobot_hemidiff.cli import quickstart
from lerobot_hemidiff.coordination import (
    DEFAULT_LEFT_ARM,
    DEFAULT_RIGHT_ARM,
    BimanualKinematics,
    CoordinationEnergy,
    CoordinationGuidance,
    DemonstrationReference,
    load_episodes,
    load_robot_description,
    relative_pose_errors,
)

RESULTS = Path(__file__).parent / "results" / "coordination"
BIN = Path(sys.executable).parent
MACHINE = f"{platform.machine()}, {os.cpu_count()} CPU cores, no GPU"


def _kinematics() -> BimanualKinematics:
    return BimanualKinematics(load_robot_description(None), DEFAULT_LEFT_ARM, DEFAULT_RIGHT_ARM)


def _median_ms(fn, repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1e3 * float(np.median(times))


def _home_demos(seed: int = 0, episodes: int = 5, length: int = 30) -> list[np.ndarray]:
    """Consistent synthetic demos: one smooth joint trajectory around the home pose plus small per-episode noise."""
    from gym_bimanual.robot import HOME_QPOS

    rng = np.random.default_rng(seed)
    t = np.linspace(0, 1, length)[:, None]
    base = HOME_QPOS + 0.3 * np.sin(2 * np.pi * t + rng.uniform(0, 6, 14))
    return [(base + 0.02 * rng.normal(size=base.shape)).astype(np.float32) for _ in range(episodes)]


def stage_fk(repeats: int) -> dict:
    """FK of both arms, FK + backward, and one full guide step (energy + gradient) on batch 64 x horizon 16."""
    from diffusers import DDPMScheduler

    kinematics = _kinematics()
    joints = (torch.rand(64, 16, 14) * 2 - 1).requires_grad_(True)

    def fk():
        with torch.no_grad():
            kinematics(joints)

    def fk_backward():
        left, right = kinematics(joints)
        torch.autograd.grad(left.sum() + right.sum(), joints)

    demos = _home_demos()
    stacked = np.concatenate(demos)
    energy = CoordinationEnergy(kinematics, torch.from_numpy(stacked.min(0)), torch.from_numpy(stacked.max(0)))
    guidance = CoordinationGuidance(energy, DemonstrationReference.from_episodes(kinematics, demos))
    scheduler = DDPMScheduler(num_train_timesteps=100, beta_schedule="squaredcos_cap_v2")
    scheduler.set_timesteps(100)
    guide = guidance.chunk_guide(scheduler, 16, current_step=torch.zeros(64))
    sample, eps = torch.rand(64, 16, 14) * 2 - 1, torch.zeros(64, 16, 14)

    def guide_step():
        guide(sample, eps, scheduler.timesteps[50])

    return {
        "batch": 64,
        "horizon": 16,
        "repeats": repeats,
        "fk_ms": _median_ms(fk, repeats),
        "fk_backward_ms": _median_ms(fk_backward, repeats),
        "guide_step_ms": _median_ms(guide_step, repeats),
    }


def _sample(scheduler, steps: int, noise: torch.Tensor, guide=None) -> torch.Tensor:
    generator = torch.Generator().manual_seed(1)
    scheduler.set_timesteps(steps)
    x = noise
    for t in scheduler.timesteps:
        eps = torch.zeros_like(x)
        if guide is not None:
            eps = guide(x, eps, t)
        x = scheduler.step(eps, t, x, generator=generator).prev_sample
    return x


def stage_synthetic(lambdas: list[float], batch: int) -> dict:
    """Final relative-pose error after DDPM-100 / DDIM-10 sampling with a zero-noise model, per lambda, and the
    guidance's time per chunk (batch 1, horizon 16)."""
    from diffusers import DDIMScheduler, DDPMScheduler

    kinematics = _kinematics()
    demos = _home_demos()
    stacked = np.concatenate(demos)
    energy = CoordinationEnergy(kinematics, torch.from_numpy(stacked.min(0)), torch.from_numpy(stacked.max(0)))
    reference = DemonstrationReference.from_episodes(kinematics, demos)
    start = torch.randint(0, 14, (batch,), generator=torch.Generator().manual_seed(0))
    rows = []
    for kind, steps in (("DDPM", 100), ("DDIM", 10)):
        scheduler_cls = DDPMScheduler if kind == "DDPM" else DDIMScheduler
        scheduler = scheduler_cls(num_train_timesteps=100, beta_schedule="squaredcos_cap_v2", clip_sample=True)
        for lam in lambdas:
            guide = CoordinationGuidance(energy, reference, coordination_lambda=lam).chunk_guide(
                scheduler, 16, current_step=start
            )
            x = _sample(scheduler, steps, torch.randn(batch, 16, 14, generator=torch.Generator().manual_seed(2)), guide)
            terms = energy.per_action(x, guide.ref_translation, guide.ref_rotation)
            one = CoordinationGuidance(energy, reference, coordination_lambda=lam).chunk_guide(
                scheduler, 16, current_step=torch.zeros(1)
            )
            noise = torch.randn(1, 16, 14)
            chunk_ms = _median_ms(functools.partial(_sample, scheduler, steps, noise, one), 5)
            rows.append({
                "scheduler": f"{kind}-{steps}",
                "lambda": lam,
                "translation_error_cm": 100 * float(terms["translation_error"].mean()),
                "rotation_error_rad": float(terms["rotation_error"].mean()),
                "energy": float(terms["energy"].sum(-1).mean()),
                "sampling_loop_ms_per_chunk": chunk_ms,
            })
            print(json.dumps(rows[-1]), flush=True)
    return {"batch": batch, "horizon": 16, "model": "zero noise prediction (eps = 0)", "rows": rows}


def _run(cmd: list) -> None:
    print("$", " ".join(map(str, cmd)), flush=True)
    subprocess.run([str(c) for c in cmd], check=True)


def _main_job_args(task: str, args, workdir: Path) -> argparse.Namespace:
    """The main job's settings (`hemidiff-quickstart`'s defaults) for one task, with this run's overrides."""
    argv = ["--task", f"{task}-v0", "--workdir", str(workdir / task), "--seed", str(args.seed)]
    for flag in ("episodes", "steps"):
        if getattr(args, flag) is not None:
            argv += [f"--{flag}", str(getattr(args, flag))]
    if args.modalities:
        argv += ["--modalities", *args.modalities]
    return quickstart.parse_args(argv)


def _train(task: str, args, workdir: Path) -> tuple[Path, Path, object]:
    """Demos and one HemiDiff for ``task`` exactly as the main job makes them (stages 1-2 of the quickstart)."""
    job = _main_job_args(task, args, workdir)
    data, train_dir = job.workdir / "data", job.workdir / "train"
    modalities = quickstart.sensor_modalities(job)
    _run(quickstart.demo_command(job, data, modalities))
    checkpoint = train_dir / "checkpoints" / "last" / "pretrained_model"
    if not (checkpoint / "model.safetensors").exists():
        _run(quickstart.train_command(job, data, train_dir, modalities))
    return data, checkpoint, job


def _evaluate(task: str, checkpoint: Path, data: Path, lam: float, args, job) -> dict:
    """Success, executed relative-pose error vs the demonstrations and chunk time for one lambda."""
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.envs.factory import make_env, make_env_pre_post_processors
    from lerobot.envs.utils import close_envs
    from lerobot.policies.factory import make_policy, make_pre_post_processors
    from lerobot.scripts.lerobot_eval import rollout

    from lerobot_hemidiff.env_config import BimanualEnvConfig

    box = job.workspace_box
    difficulty = json.loads(job.difficulty) if job.difficulty.startswith("{") else job.difficulty
    env_cfg = BimanualEnvConfig(
        task=f"{task}-v0", difficulty=difficulty, modalities=quickstart.sensor_modalities(job),
        num_points=job.num_points, workspace_box=[list(box[:3]), list(box[3:])],
    )
    policy_cfg = PreTrainedConfig.from_pretrained(checkpoint)
    if not hasattr(policy_cfg, "coordination_lambda"):
        raise SystemExit(f"{type(policy_cfg).__name__} has no `coordination_lambda` field: the policy does not wire guidance yet")
    policy_cfg.pretrained_path = checkpoint
    policy_cfg.device = "cpu"
    policy_cfg.coordination_lambda = lam
    policy_cfg.coordination_last_k_steps = args.last_k_steps
    policy = make_policy(cfg=policy_cfg, env_cfg=env_cfg).eval()
    preprocessor, postprocessor = make_pre_post_processors(
        policy_cfg=policy_cfg, pretrained_path=checkpoint, preprocessor_overrides={"device_processor": {"device": "cpu"}}
    )
    env_pre, env_post = make_env_pre_post_processors(env_cfg=env_cfg, policy_cfg=policy_cfg)
    chunk_times = []
    predict = policy.predict_action_chunk

    def timed_predict(*a, **k):
        start = time.perf_counter()
        out = predict(*a, **k)
        chunk_times.append(time.perf_counter() - start)
        return out

    policy.predict_action_chunk = timed_predict
    kinematics = _kinematics()
    _, demo_states = load_episodes(data)
    reference = DemonstrationReference.from_episodes(kinematics, demo_states, window=5)
    envs = make_env(env_cfg, n_envs=1)
    env = next(iter(next(iter(envs.values())).values()))
    successes, translation, rotation = [], [], []
    for seed in range(args.eval_seed, args.eval_seed + args.eval_episodes):
        torch.manual_seed(seed)  # the same diffusion noise per episode for every lambda (common random numbers)
        with torch.no_grad():
            out = rollout(env, policy, env_pre, env_post, preprocessor, postprocessor, seeds=[seed], return_observations=True)
        done = out["done"][0].numpy()
        steps = int(np.argmax(done)) + 1 if done.any() else len(done)
        states = out["observation"]["observation.state"][0, :steps]
        t_ref, R_ref = reference.at_steps(torch.arange(steps))
        t_err, r_err = relative_pose_errors(kinematics.relative_pose(states), t_ref, R_ref)
        successes.append(bool(out["success"][0].any()))
        translation.append(float(t_err.mean()))
        rotation.append(float(r_err.mean()))
    close_envs(envs)
    return {
        "lambda": lam,
        "last_k_steps": args.last_k_steps,
        "episodes": args.eval_episodes,
        "success_rate": float(np.mean(successes)),
        "executed_translation_error_cm": 100 * float(np.mean(translation)),
        "executed_rotation_error_rad": float(np.mean(rotation)),
        "chunk_ms": 1e3 * float(np.mean(chunk_times)),
        "chunks": len(chunk_times),
        "per_episode": {
            "seed": list(range(args.eval_seed, args.eval_seed + args.eval_episodes)),
            "success": successes,
            "executed_translation_error_cm": [100 * t for t in translation],
            "executed_rotation_error_rad": rotation,
        },
    }


def stage_policy(args, results: dict) -> None:
    policy_results = results.setdefault("policy", {"config": {}, "tasks": {}})
    for task in args.tasks:
        data, checkpoint, job = _train(task, args, args.workdir.resolve())
        policy_results["config"][task] = {
            **{k: getattr(job, k) for k in ("difficulty", "episodes", "modalities", "num_points", "workspace_box",
                                             "steps", "batch_size", "down_dims", "seed")},
            **{k: getattr(args, k) for k in ("eval_episodes", "eval_seed", "threads")},
        }
        commands = policy_results.setdefault("commands", {}).setdefault(task, [])
        if args.command not in commands:
            commands.append(args.command)
        rows = policy_results["tasks"].setdefault(task, {})
        for lam in args.lambdas:
            key = str(lam) if args.last_k_steps is None else f"{lam}, last {args.last_k_steps}"
            if key in rows:
                continue
            rows[key] = _evaluate(task, checkpoint, data, lam, args, job)
            print(task, key, json.dumps(rows[key]), flush=True)
            write(results)  # resumable: every finished (task, lambda, guided steps) is kept


def write(results: dict) -> None:
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.with_suffix(".json").write_text(json.dumps(results, indent=2) + "\n")
    lines = ["# Coordination energy expert", "", f"Machine: {results['meta']['machine']}.", ""]
    if "fk" in results:
        fk = results["fk"]
        lines += [
            f"## FK cost (`{fk['command']}`)", "",
            (
                f"Batch {fk['batch']} x horizon {fk['horizon']} (both arms), median of {fk['repeats']}, "
                f"{fk['torch_threads']} torch thread(s):"
            ),
            "",
            "| FK | FK + backward | one guide step (energy + gradient) |", "|---|---|---|",
            f"| {fk['fk_ms']:.2f} ms | {fk['fk_backward_ms']:.2f} ms | {fk['guide_step_ms']:.2f} ms |", "",
        ]
    if "synthetic" in results:
        syn = results["synthetic"]
        lines += [
            f"## Guidance with a zero-noise model (`{syn['command']}`)", "",
            (
                f"Synthetic demonstrations around the home pose; {syn['batch']} chunks of horizon {syn['horizon']}; "
                "mean relative TCP pose error of the final samples against the reference; sampling-loop time per "
                f"chunk (batch 1, {syn['torch_threads']} torch thread(s)) includes the guidance."
            ),
            "",
            "| scheduler | lambda | translation error (cm) | rotation error (rad) | energy | loop ms / chunk |",
            "|---|---|---|---|---|---|",
        ]
        lines += [
            f"| {r['scheduler']} | {r['lambda']} | {r['translation_error_cm']:.2f} | {r['rotation_error_rad']:.3f} | "
            f"{r['energy']:.1f} | {r['sampling_loop_ms_per_chunk']:.1f} |"
            for r in syn["rows"]
        ]
        lines.append("")
    if results.get("policy", {}).get("tasks"):
        pol = results["policy"]
        lines += [
            "## Trained policies", "",
            *[f"- {task}: " + "; ".join(f"`{c}`" for c in cmds) for task, cmds in pol.get("commands", {}).items()],
            "", f"Settings: `{json.dumps(pol['config'])}`.", "",
            (
                "Guided steps: `all` = every reverse step (`coordination_last_k_steps=None`, the paper's scheme), "
                "`last k` = only the k least noisy of DDPM's 100 (the policy's default is k = 10). Each episode seeds "
                "torch with its environment seed (the same noise for every row); ms / chunk is the mean time of one "
                "`predict_action_chunk` in the closed loop. Executed error: the mean over each episode's steps of the "
                "relative TCP pose (from `observation.state`) against the demonstrations' time-indexed reference."
            ),
            "",
            ("| task | lambda | guided steps | success | executed translation error (cm) | executed rotation error (rad) "
             "| ms / chunk |"),
            "|---|---|---|---|---|---|---|",
        ]
        for task, rows in pol["tasks"].items():
            lines += [
                f"| {task} | {r.get('lambda', key)} | {_guided_steps(r, key)} | "
                f"{r['success_rate']:.2f} ({round(r['success_rate'] * r['episodes'])}/{r['episodes']}) | "
                f"{r['executed_translation_error_cm']:.2f} | {r['executed_rotation_error_rad']:.3f} | "
                f"{r['chunk_ms']:.0f} |"
                for key, r in rows.items()
            ]
        lines += ["", *[f"- {note}" for note in pol.get("notes", [])], ""]
    RESULTS.with_suffix(".md").write_text("\n".join(lines))


def _guided_steps(row: dict, key: str) -> str:
    if float(row.get("lambda", key)) == 0:
        return "none"
    return "all" if row.get("last_k_steps") is None else f"last {row['last_k_steps']}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("stage", choices=("fk", "synthetic", "policy"), help="which measurement to run")
    parser.add_argument("--repeats", type=int, default=50, help="fk: timing repeats (median reported)")
    parser.add_argument("--batch", type=int, default=16, help="synthetic: chunks sampled per setting")
    parser.add_argument("--lambdas", type=float, nargs="+", default=[0.0, 0.5, 1.0, 2.0], help="coordination_lambda values")
    parser.add_argument("--tasks", nargs="+", default=["LiftTray", "Handover"], help="policy: gym_bimanual tasks")
    parser.add_argument("--episodes", type=int, default=None, help="policy: scripted demos per task (default: the "
                        "main job's); demos, sensors and training otherwise follow `hemidiff-quickstart`'s defaults")
    parser.add_argument("--modalities", nargs="+", default=None, help="policy: expert modalities (default: main job's)")
    parser.add_argument("--steps", type=int, default=None, help="policy: training steps (default: the main job's)")
    parser.add_argument("--eval-episodes", type=int, default=20, help="policy: evaluation episodes per lambda")
    parser.add_argument("--eval-seed", type=int, default=10_000, help="policy: first evaluation seed")
    parser.add_argument("--seed", type=int, default=0, help="policy: seed of demos and training")
    parser.add_argument("--workdir", type=Path, default=Path("runs/coordination"), help="policy: data and checkpoints "
                        "(<workdir>/<task>/{data,train}, the main job's layout: a quickstart workdir can be reused)")
    parser.add_argument("--last-k-steps", type=int, default=None, help="policy: guide only the last k reverse steps "
                        "(`coordination_last_k_steps`; default: every step)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    path = RESULTS.with_suffix(".json")
    results = json.loads(path.read_text()) if path.exists() else {}
    results["meta"] = {"machine": MACHINE}
    command = args.command = " ".join(["python", "benchmarks/coordination.py", *sys.argv[1:]])
    if args.stage == "fk":
        results["fk"] = {"command": command, "torch_threads": args.threads, **stage_fk(args.repeats)}
    elif args.stage == "synthetic":
        results["synthetic"] = {
            "command": command, "torch_threads": args.threads, **stage_synthetic(args.lambdas, args.batch)
        }
    else:
        results.setdefault("policy", {"config": {}, "tasks": {}}).pop("command", None)
        stage_policy(args, results)
    write(results)
    print(RESULTS.with_suffix(".md").read_text())


if __name__ == "__main__":
    main()
