"""Coordination energy expert: FK cost, guidance on a synthetic model, and trained policies vs coordination_lambda.

Run from the repository root (each stage is resumable; results merge into one file):

    .venv/bin/python -m benchmarks.coordination fk          # FK, FK+backward, one guide step: batch 64 x horizon 16
    .venv/bin/python -m benchmarks.coordination synthetic   # guided vs unguided sampling with a zero-noise model
    .venv/bin/python -m benchmarks.coordination policy      # LiftTray + Handover: demos -> lerobot-train -> eval per lambda
    .venv/bin/python -m benchmarks.coordination policy --tasks LiftTray --episodes 2 --steps 4 --eval-episodes 1 \
        --lambdas 0 --workdir /tmp/c --results /tmp/c       # a tiny trial of the whole chain

Each stage writes its section (``fk``, ``synthetic``, ``policy``) of ``benchmarks/results/coordination/``
(``results.json``, ``report.md``). The ``policy`` stage records scripted demos with
``hemidiff-demos``, trains one HemiDiff per task with ``lerobot-train --policy.type=hemidiff`` (skipped when the
checkpoint exists), then evaluates the same checkpoint for every ``coordination_lambda`` through LeRobot's own
evaluation rollout on ``--env.type=bimanual`` (``lerobot_hemidiff.workflows.rollout``), recording success, the mean
executed relative TCP pose error against the demonstrations' time-indexed reference (from their ``observation.state``,
window 5), and the time per action chunk (the policy's own ``last_info["chunk_seconds"]``; the extra cost of guidance is the
difference to lambda = 0). Each evaluation episode seeds torch
with its environment seed, so every lambda starts from the same diffusion noise. ``--last-k-steps k`` guides only
the last k reverse steps (the policy's default is 10; this script's default guides every step, the paper's scheme).
A finished (task, lambda, guided steps) entry is not recomputed.
"""

from __future__ import annotations

import argparse
import functools
import json
import time
from pathlib import Path

import numpy as np
import torch

from benchmarks import provenance, runner, schema, synthetic_guidance
from benchmarks.synthetic_guidance import kinematics as _kinematics
from lerobot_hemidiff.coordination import (
    CoordinationGuidance,
    DemonstrationReference,
    load_episodes,
    relative_pose_errors,
)
from lerobot_hemidiff.sampling import reverse_diffusion
from lerobot_hemidiff.workflows import main_job, rollout

SUITE = "coordination"
TITLE = "Coordination energy expert"
FK_COLUMNS = [schema.column("fk_ms", "FK", "{fk_ms:.2f} ms"),
              schema.column("fk_backward_ms", "FK + backward", "{fk_backward_ms:.2f} ms"),
              schema.column("guide_step_ms", "one guide step (energy + gradient)", "{guide_step_ms:.2f} ms")]
SYNTHETIC_COLUMNS = [
    schema.column("scheduler"), schema.column("lambda"),
    schema.column("translation_error_cm", "translation error (cm)", "{translation_error_cm:.2f}"),
    schema.column("rotation_error_rad", "rotation error (rad)", "{rotation_error_rad:.3f}"),
    schema.column("energy", fmt="{energy:.1f}"),
    schema.column("sampling_loop_ms_per_chunk", "loop ms / chunk", "{sampling_loop_ms_per_chunk:.1f}"),
]
POLICY_COLUMNS = [
    schema.column("task"), schema.column("lambda"), schema.column("guided", "guided steps"),
    schema.column("success_rate", "success", "{success_rate:.2f} ({successes}/{episodes})"),
    schema.column("executed_translation_error_cm", "executed translation error (cm)",
                  "{executed_translation_error_cm:.2f}"),
    schema.column("executed_rotation_error_rad", "executed rotation error (rad)", "{executed_rotation_error_rad:.3f}"),
    schema.column("chunk_ms", "ms / chunk", "{chunk_ms:.0f}"),
]
POLICY_DESCRIPTION = (
    "Guided steps: `all` = every reverse step (`coordination_last_k_steps=None`, the paper's scheme), `last k` = only "
    "the k least noisy of DDPM's 100 (the policy's default is k = 10). Each episode seeds torch with its environment "
    "seed (the same noise for every row); ms / chunk is the mean time of one `predict_action_chunk` in the closed "
    "loop. Executed error: the mean over each episode's steps of the relative TCP pose (from `observation.state`) "
    "against the demonstrations' time-indexed reference. Each row records the command that measured it."
)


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

    guidance = CoordinationGuidance(*synthetic_guidance.energy_and_reference(kinematics, _home_demos()))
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
    """The policy's reverse loop with a zero-noise model (eps = 0 before guidance)."""
    scheduler.set_timesteps(steps)
    return reverse_diffusion(scheduler, lambda x, t: torch.zeros_like(x), noise,
                             generator=torch.Generator().manual_seed(1), guide=guide)


def stage_synthetic(lambdas: list[float], batch: int) -> list[dict]:
    """Final relative-pose error after DDPM-100 / DDIM-10 sampling with a zero-noise model, per lambda, and the
    guidance's time per chunk (batch 1, horizon 16)."""
    from diffusers import DDIMScheduler, DDPMScheduler

    kinematics = _kinematics()
    energy, reference = synthetic_guidance.energy_and_reference(kinematics, _home_demos())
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
    return rows


def _run(cmd: list, log: Path) -> None:
    runner.run(cmd, log=log, echo=True)


def _main_job(task: str, args, workdir: Path) -> main_job.MainJob:
    """The main job's settings (`hemidiff-quickstart`'s defaults) for one task, with this run's overrides."""
    overrides = {name: getattr(args, name) for name in ("episodes", "steps") if getattr(args, name) is not None}
    return main_job.MainJob(main_job.MainJobOptions(task=f"{task}-v0", workdir=workdir / task, seed=args.seed,
                                                    modalities=args.modalities or None, **overrides))


def _train(task: str, args, workdir: Path) -> tuple[Path, Path, object]:
    """Demos and one HemiDiff for ``task`` exactly as the main job makes them (stages 1-2 of the quickstart)."""
    job = _main_job(task, args, workdir)
    _run(main_job.demo_command(job, job.data_dir), job.workdir / "demos.log")
    if not (job.checkpoint / "model.safetensors").exists():
        _run(main_job.train_command(job, job.data_dir, job.train_dir), job.workdir / "train.log")
    return job.data_dir, job.checkpoint, job


def _evaluate(task: str, checkpoint: Path, data: Path, lam: float, args, job) -> dict:
    """Success, executed relative-pose error vs the demonstrations and chunk time for one lambda."""
    setup = rollout.load(job.env_config(), checkpoint, coordination_lambda=lam, coordination_last_k_steps=args.last_k_steps)
    kinematics = _kinematics()
    _, demo_states = load_episodes(data)
    reference = DemonstrationReference.from_episodes(kinematics, demo_states, window=5)
    successes, translation, rotation, chunk_seconds = [], [], [], []
    seeds = list(range(args.eval_seed, args.eval_seed + args.eval_episodes))
    for seed in seeds:
        episode = rollout.episode(setup, seed, return_observations=True)
        states = episode.observations["observation.state"]
        t_ref, R_ref = reference.at_steps(torch.arange(episode.steps))
        t_err, r_err = relative_pose_errors(kinematics.relative_pose(states), t_ref, R_ref)
        successes.append(episode.success)
        translation.append(float(t_err.mean()))
        rotation.append(float(r_err.mean()))
        chunk_seconds += [chunk["chunk_seconds"] for chunk in episode.chunks]
    setup.close()
    return {
        "task": task,
        "lambda": lam,
        "last_k_steps": args.last_k_steps,
        "episodes": args.eval_episodes,
        "success_rate": float(np.mean(successes)),
        "executed_translation_error_cm": 100 * float(np.mean(translation)),
        "executed_rotation_error_rad": float(np.mean(rotation)),
        "chunk_ms": 1e3 * float(np.mean(chunk_seconds)),
        "chunks": len(chunk_seconds),
        "per_episode": {
            "seed": seeds,
            "success": successes,
            "executed_translation_error_cm": [100 * t for t in translation],
            "executed_rotation_error_rad": rotation,
        },
    }


def row_key(row: dict) -> str:
    """A policy row's identity: task, lambda and guided steps (a finished one is not recomputed)."""
    k = row.get("last_k_steps")
    return f"{row['task']}|{float(row['lambda'])}" + ("" if k is None else f", last {k}")


def policy_section(rows: list[dict], prov: dict, settings: dict, notes: list[str] = ()) -> dict:
    for row in rows:
        row["guided"] = _guided_steps(row)
        row["successes"] = round(row["success_rate"] * row["episodes"])
    return schema.section("policy", "Trained policies", POLICY_COLUMNS, rows, provenance=prov, settings=settings,
                          description=POLICY_DESCRIPTION, notes=notes)


def stage_policy(args, run: provenance.Run) -> None:
    existing = args.results / "results.json"
    old = schema.load(existing) if existing.exists() else None
    previous = next((s for s in old["sections"] if s["name"] == "policy"), None) if old else None
    rows = {row_key(r): r for r in previous["rows"]} if previous else {}
    settings = previous["settings"] if previous else {"tasks": {}}
    for task in args.tasks:
        data, checkpoint, job = _train(task, args, args.workdir.resolve())
        settings["tasks"][task] = {
            **{k: getattr(job, k) for k in ("difficulty", "modalities", "cameras", "image_size", "num_points",
                                             "workspace_box", "steps", "seed")},
            "episodes": job.options.episodes,
            "batch_size": job.options.batch_size or job.train["batch_size"],
            "down_dims": job.options.down_dims or job.train["policy"]["down_dims"],
            **{k: getattr(args, k) for k in ("eval_episodes", "eval_seed", "threads")},
        }
        for lam in args.lambdas:
            key = row_key({"task": task, "lambda": lam, "last_k_steps": args.last_k_steps})
            if key in rows:
                continue
            rows[key] = {**_evaluate(task, checkpoint, data, lam, args, job), "command": run.command}
            print(key, json.dumps(rows[key]), flush=True)
            # resumable: every finished (task, lambda, guided steps) is kept
            prov = run.finish(**({"earlier_rows": previous["provenance"]} if previous else {}))  # keep the history
            sec = policy_section(list(rows.values()), prov, settings, previous["notes"] if previous else [])
            schema.merge(args.results, SUITE, TITLE, sec)


def _guided_steps(row: dict) -> str:
    if float(row["lambda"]) == 0:
        return "none"
    return "all" if row.get("last_k_steps") is None else f"last {row['last_k_steps']}"


def main(argv: list[str] | None = None) -> None:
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
    args, run = schema.start(parser, SUITE, argv)
    torch.set_num_threads(args.threads)
    if args.stage == "fk":
        settings = {"batch": 64, "horizon": 16, "repeats": args.repeats, "torch_threads": args.threads}
        sec = schema.section("fk", "FK cost", FK_COLUMNS, [stage_fk(args.repeats)], provenance=run.finish(),
                             settings=settings, description="Both arms, median of the repeats.")
    elif args.stage == "synthetic":
        settings = {"batch": args.batch, "horizon": 16, "model": "zero noise prediction (eps = 0)",
                    "torch_threads": args.threads}
        sec = synthetic_section(stage_synthetic(args.lambdas, args.batch), run.finish(), settings)
    else:
        stage_policy(args, run)
        return
    schema.merge(args.results, SUITE, TITLE, sec)


def synthetic_section(rows: list[dict], prov: dict, settings: dict) -> dict:
    return schema.section(
        "synthetic", "Guidance with a zero-noise model", SYNTHETIC_COLUMNS, rows, provenance=prov, settings=settings,
        description="Synthetic demonstrations around the home pose; mean relative TCP pose error of the final samples "
        "against the reference; the sampling-loop time per chunk (batch 1) includes the guidance.")


if __name__ == "__main__":
    main()
