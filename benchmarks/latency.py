"""HemiDiff inference latency per action chunk and training throughput, side by side with lerobot's DiffusionPolicy.

    .venv/bin/python -m benchmarks.latency --quick          # 20 timed runs per variant (the committed results)
    .venv/bin/python -m benchmarks.latency --runs 40 --threads 1
    .venv/bin/python -m benchmarks.latency --checkpoint PATH --dataset ROOT   # DDIM-k quality vs DDPM-100
    .venv/bin/python -m benchmarks.latency --runs 2 --warmup 1 --schedules DDIM-10 --train-batch 2 --results /tmp/l

One process; all variants built first, warmed up, then timed interleaved (A B C A B C ...); medians reported with
`os.getloadavg()` before and after. Observations: one 96x128 RGB camera, 512-point cloud, 16x16x4 tactile pads,
512-point semantic cloud (3 + 3 channels), 2 observation steps, horizon 16, batch 1 for inference.
Variants: lerobot DP; HemiDiff with 1 (rgb), 3 (rgb, pointcloud, tactile), 4 (+ semantic) experts, each through the
looped experts (`HemiDiffModel.composed_noise`) and through `ExpertEnsemble` on the same weights (the sampling of
`HemiDiffPolicy.predict_action_chunk`, which now uses the ensemble; the committed results predate that wiring and
timed the policy's then-looped `predict_action_chunk`);
3 experts with coordination guidance (a stand-in: `CoordinationGuidance.chunk_guide` on the packaged robot with a
synthetic reference, passed to the reverse loop, every step guided, since the guide is not wired into the policy);
DDPM-100 vs DDIM-10/16. Training variants: the policy's looped experts, and `HemiDiffModel.batch_experts` (the
batched ensemble). Writes the sections `inference` and `training` (and `quality` with `--checkpoint`) of
`benchmarks/results/latency/` (`results.json`, `report.md`).
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig
from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy

from benchmarks import schema
from lerobot_hemidiff.composition import compose_noise
from lerobot_hemidiff.configuration_hemidiff import ExpertSpec, HemiDiffConfig
from lerobot_hemidiff.experts.ensemble import ExpertEnsemble
from lerobot_hemidiff.modeling_hemidiff import HemiDiffPolicy
from lerobot_hemidiff.sampling import make_noise_scheduler, reverse_diffusion

SUITE = "latency"
TITLE = "HemiDiff latency per action chunk and training throughput, side by side with LeRobot's DiffusionPolicy"
ACTION, STATE = "action", "observation.state"
IMAGE = "observation.images.top"
SHAPES = {
    STATE: (FeatureType.STATE, (14,)),
    IMAGE: (FeatureType.VISUAL, (3, 96, 128)),
    "observation.pointcloud": (FeatureType.STATE, (512, 6)),
    "observation.tactile": (FeatureType.STATE, (16, 16, 4)),
    "observation.semantic": (FeatureType.STATE, (512, 6)),
}
EXPERTS = {
    1: ["rgb"],
    3: ["rgb", "pointcloud", "tactile"],
    4: ["rgb", "pointcloud", "tactile", "semantic"],
}
KEY_OF = {
    "rgb": IMAGE,
    "pointcloud": "observation.pointcloud",
    "tactile": "observation.tactile",
    "semantic": "observation.semantic",
}
SCHEDULES = {
    "DDPM-100": ("DDPM", 100),
    "DDIM-10": ("DDIM", 10),
    "DDIM-16": ("DDIM", 16),
}


def features(keys: list[str]) -> dict[str, PolicyFeature]:
    return {k: PolicyFeature(type=SHAPES[k][0], shape=SHAPES[k][1]) for k in [STATE, *keys]}


def dp_policy() -> DiffusionPolicy:
    """lerobot's DP: one RGB camera, HemiDiff's default U-Net sizes and horizon."""
    config = DiffusionConfig(
        input_features=features([IMAGE]),
        output_features={ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(14,))},
        pretrained_backbone_weights=None,
        use_group_norm=True,
        crop_shape=None,
        horizon=16,
        n_action_steps=8,
        down_dims=(64, 128, 256),
        device="cpu",
        push_to_hub=False,
    )
    return DiffusionPolicy(config)


def hemidiff_policy(n_experts: int) -> HemiDiffPolicy:
    modalities = EXPERTS[n_experts]
    config = HemiDiffConfig(
        input_features=features([KEY_OF[m] for m in modalities]),
        output_features={ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(14,))},
        experts=[ExpertSpec(name=m, modality=m) for m in modalities],
        device="cpu",
        push_to_hub=False,
    )
    return HemiDiffPolicy(config)


def observation(keys: list[str], batch_size: int, seed: int = 0) -> dict[str, torch.Tensor]:
    gen = torch.Generator().manual_seed(seed)
    return {k: torch.rand(batch_size, 2, *SHAPES[k][1], generator=gen) * 2 - 1 for k in [STATE, *keys]}


_SCHEDULERS: dict = {}


def set_schedule(policy, schedule: str) -> None:
    """Point either policy at one scheduler (DDPM or DDIM) and step count (built once); the weights are unchanged."""
    kind, steps = SCHEDULES[schedule]
    cached = _SCHEDULERS.get((id(policy), schedule))
    if cached is not None:
        policy.config.noise_scheduler_type, policy.config.num_inference_steps = (
            kind,
            steps,
        )
        if isinstance(policy, DiffusionPolicy):
            policy.diffusion.noise_scheduler, policy.diffusion.num_inference_steps = (
                cached,
                steps,
            )
        else:
            policy.noise_scheduler = cached
        return
    policy.config.noise_scheduler_type, policy.config.num_inference_steps = kind, steps
    if isinstance(policy, DiffusionPolicy):
        from lerobot.policies.diffusion.modeling_diffusion import _make_noise_scheduler

        cfg = policy.config
        policy.diffusion.noise_scheduler = _make_noise_scheduler(
            kind,
            num_train_timesteps=cfg.num_train_timesteps,
            beta_start=cfg.beta_start,
            beta_end=cfg.beta_end,
            beta_schedule=cfg.beta_schedule,
            clip_sample=cfg.clip_sample,
            clip_sample_range=cfg.clip_sample_range,
            prediction_type=cfg.prediction_type,
        )
        policy.diffusion.num_inference_steps = steps
        _SCHEDULERS[(id(policy), schedule)] = policy.diffusion.noise_scheduler
    else:
        policy.noise_scheduler = _SCHEDULERS[(id(policy), schedule)] = make_noise_scheduler(policy.config)


def batched_chunk(
    policy: HemiDiffPolicy,
    ensemble: ExpertEnsemble | None,
    batch: dict,
    noise: torch.Tensor,
    guide=None,
) -> torch.Tensor:
    """`HemiDiffPolicy.predict_action_chunk`'s sampling with the experts evaluated by `ensemble.prepare_chunk`, or
    one after another (`HemiDiffModel.composed_noise`, the loop path) when `ensemble` is None."""
    model = policy.ema_model if policy.ema_model is not None else policy.model
    conds, available = model.encode(batch)
    weights = model.router(conds, available, policy._enabled_experts(noise.device))
    steps = policy.config.num_inference_steps or policy.config.num_train_timesteps
    policy.noise_scheduler.set_timesteps(steps, device=noise.device)
    if ensemble is None:

        def predict_noise(sample, t):
            return model.composed_noise(sample, t.expand(noise.shape[0]), conds, weights)
    else:
        denoiser = ensemble.prepare_chunk(conds, policy.noise_scheduler.timesteps)

        def predict_noise(sample, t):
            return compose_noise(denoiser.at(sample, t), *weights, model.arm_masks)

    generator = torch.Generator().manual_seed(0)
    actions = reverse_diffusion(
        policy.noise_scheduler,
        predict_noise,
        noise,
        generator=generator,
        guide=guide,
    )
    start = policy.config.n_obs_steps - 1
    return actions[:, start : start + policy.config.n_action_steps]


def guidance_factory(policy: HemiDiffPolicy) -> Callable:
    """A coordination guide from the coordination module's API on the packaged robot and a synthetic reference (the
    benchmark has no dataset, so the policy's own guide factory would skip guidance)."""
    from gym_bimanual.robot import HOME_QPOS

    from benchmarks import synthetic_guidance
    from lerobot_hemidiff.coordination import CoordinationGuidance

    rng = np.random.default_rng(0)
    phase = np.linspace(0, 1, 60)[:, None]
    demos = [(HOME_QPOS + 0.3 * np.sin(2 * np.pi * phase + rng.uniform(0, 6, 14))).astype(np.float32) for _ in range(4)]
    energy, reference = synthetic_guidance.energy_and_reference(synthetic_guidance.kinematics(), demos)
    guidance = CoordinationGuidance(energy, reference, 1.0)

    def make(pol, batch):
        return guidance.chunk_guide(
            pol.noise_scheduler,
            pol.config.horizon,
            current_step=torch.zeros(1),
            current_action_index=pol.config.n_obs_steps - 1,
        )

    return make


def interleaved(variants: dict[str, Callable], runs: int, warmup: int) -> dict[str, list[float]]:
    """Seconds per call of every variant, timed A B C A B C ... after `warmup` rounds."""
    for _ in range(warmup):
        for fn in variants.values():
            fn()
    times = {name: [] for name in variants}
    for _ in range(runs):
        for name, fn in variants.items():
            start = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - start)
    return times


def summary(samples: list[float]) -> dict:
    q = statistics.quantiles(samples, n=4)
    return {
        "median": statistics.median(samples),
        "p25": q[0],
        "p75": q[2],
        "n": len(samples),
    }


def inference_variants(schedules: list[str], compile: bool) -> tuple[dict[str, Callable], dict]:
    dp = dp_policy().eval()
    policies = {n: hemidiff_policy(n).eval() for n in EXPERTS}
    ensembles = {n: ExpertEnsemble(p.ema_model.experts) for n, p in policies.items()}
    guided = hemidiff_policy(3).eval()
    guided.load_state_dict(policies[3].state_dict())
    make_guide = guidance_factory(guided)
    noise = torch.randn(1, 16, 14, generator=torch.Generator().manual_seed(0))
    variants: dict[str, Callable] = {}
    meta = {}

    def scheduled(policy, schedule, fn):
        def run():
            set_schedule(policy, schedule)
            with torch.no_grad():
                return fn()

        return run

    dp_obs = observation([IMAGE], 1)
    obs3 = observation([KEY_OF[m] for m in EXPERTS[3]], 1)
    for schedule in schedules:
        variants[f"dp|{schedule}"] = scheduled(dp, schedule, lambda: dp.predict_action_chunk(dp_obs, noise=noise))
        for n, policy in policies.items():
            obs = observation([KEY_OF[m] for m in EXPERTS[n]], 1)
            variants[f"hemidiff-{n}-loop|{schedule}"] = scheduled(
                policy,
                schedule,
                lambda p=policy, o=obs: batched_chunk(p, None, o, noise),
            )
            variants[f"hemidiff-{n}-batched|{schedule}"] = scheduled(
                policy,
                schedule,
                lambda p=policy, o=obs, e=ensembles[n]: batched_chunk(p, e, o, noise),
            )
        if compile:
            compiled = ExpertEnsemble(policies[3].ema_model.experts, compile=True)
            variants[f"hemidiff-3-batched-compiled|{schedule}"] = scheduled(
                policies[3],
                schedule,
                lambda e=compiled: batched_chunk(policies[3], e, obs3, noise),
            )
        variants[f"hemidiff-3-loop+guide|{schedule}"] = scheduled(
            guided, schedule, lambda: batched_chunk(guided, None, obs3, noise, guide=make_guide(guided, obs3))
        )
        variants[f"hemidiff-3-batched+guide|{schedule}"] = scheduled(
            guided,
            schedule,
            lambda: batched_chunk(guided, ensembles[3], obs3, noise, guide=make_guide(guided, obs3)),
        )
    # the batched path reproduces the loop path's actions (same noise, same weights)
    with torch.no_grad():
        for n, policy in policies.items():
            set_schedule(policy, "DDIM-10")
            obs = observation([KEY_OF[m] for m in EXPERTS[n]], 1)
            diff = batched_chunk(policy, None, obs, noise) - batched_chunk(policy, ensembles[n], obs, noise)
            meta[f"hemidiff-{n} max |loop - batched| action (DDIM-10)"] = float(diff.abs().max())
    meta["hemidiff cond dims"] = {n: e.cond_dims for n, e in ensembles.items()}
    meta["unet parameters per expert"] = sum(p.numel() for p in policies[1].model.experts[0].unet.parameters())
    return variants, meta


def training_variants(batch_size: int) -> dict[str, Callable]:
    """One optimiser step (forward + backward + AdamW, + EMA update for HemiDiff) per call."""
    variants = {}
    gen = torch.Generator().manual_seed(0)

    def batch(keys):
        b = observation(keys, batch_size)
        b[ACTION] = torch.rand(batch_size, 16, 14, generator=gen) * 2 - 1
        b["action_is_pad"] = torch.zeros(batch_size, 16, dtype=torch.bool)
        return b

    def step_fn(policy, data, update):
        optimizer = torch.optim.AdamW(policy.get_optim_params(), lr=1e-4)

        def run():
            loss, _ = policy.forward(data)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            if update:
                policy.update()

        return run

    dp = dp_policy().train()
    variants["dp"] = step_fn(dp, batch([IMAGE]), False)
    for n in (3, 4):
        data = batch([KEY_OF[m] for m in EXPERTS[n]])
        looped = hemidiff_policy(n).train()
        variants[f"hemidiff-{n}-loop"] = step_fn(looped, data, True)
        batched = hemidiff_policy(n).train()
        batched.model.batch_experts = True
        variants[f"hemidiff-{n}-batched"] = step_fn(batched, data, True)
    return variants


def checkpoint_quality(path: str, dataset: str, samples: int, schedules: list[str]) -> dict:
    """Open-loop action error of DDIM-k vs DDPM-100 on a trained checkpoint (MSE to the dataset's normalised
    actions, and to the DDPM-100 chunk, over `samples` frames, same initial noise)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.policies.factory import make_pre_post_processors

    policy = HemiDiffPolicy.from_pretrained(path).eval()
    preprocessor, _ = make_pre_post_processors(policy.config, pretrained_path=path)
    fps = LeRobotDataset(dataset, root=dataset if Path(dataset).exists() else None).fps
    delta = {k: [i / fps for i in policy.config.observation_delta_indices] for k in policy.config.input_features}
    delta[ACTION] = [i / fps for i in policy.config.action_delta_indices]
    data = LeRobotDataset(
        dataset,
        root=dataset if Path(dataset).exists() else None,
        delta_timestamps=delta,
    )
    indices = np.linspace(0, len(data) - 1, samples).astype(int)
    schedules = ["DDPM-100", *[s for s in schedules if s != "DDPM-100"]]
    errors = {s: {"to_dataset": [], "to_ddpm100": []} for s in schedules}
    start, n_act = policy.config.n_obs_steps - 1, policy.config.n_action_steps
    for i in indices:
        item = preprocessor({k: (v.unsqueeze(0) if torch.is_tensor(v) else v) for k, v in data[int(i)].items()})
        target = item[ACTION][:, start : start + n_act]
        noise = torch.randn(
            1,
            policy.config.horizon,
            policy.config.action_dim,
            generator=torch.Generator().manual_seed(int(i)),
        )
        chunks = {}
        for s in schedules:
            set_schedule(policy, s)
            chunks[s] = policy.predict_action_chunk(item, noise=noise)
        for s in schedules:
            errors[s]["to_dataset"].append(float((chunks[s] - target).pow(2).mean()))
            errors[s]["to_ddpm100"].append(float((chunks[s] - chunks["DDPM-100"]).pow(2).mean()))
    return {s: {k: statistics.mean(v) for k, v in e.items()} for s, e in errors.items()}


def profile_steps(steps: int) -> str:
    """torch.profiler tables of one denoising step: lerobot's U-Net (DP and the loop path call it per expert) vs
    the 3-expert ensemble's chunk step; plus the work per step (multiply-accumulates, weights read)."""
    from torch.profiler import profile

    policy = hemidiff_policy(3).eval()
    ensemble = ExpertEnsemble(policy.ema_model.experts)
    unet = policy.ema_model.experts[0].unet
    conds = [torch.randn(1, d) for d in ensemble.cond_dims]
    sample, t = torch.randn(1, 16, 14), torch.tensor([50])
    convs = sum(p.numel() for n, p in unet.named_parameters() if "cond_encoder" not in n and "diffusion_step" not in n)
    lines = [
        (
            f"U-Net parameters per expert: {sum(p.numel() for p in unet.parameters())}, of which convolutions "
            f"{convs} (the FiLM and step-embedding layers are precomputed per chunk by the ensemble)"
        ),
        "",
    ]
    with torch.no_grad():
        denoiser = ensemble.prepare_chunk(conds, torch.arange(99, -1, -1))
        for name, fn in (
            ("lerobot U-Net, 1 expert", lambda: unet(sample, t, conds[0])),
            ("ExpertEnsemble chunk step, 3 experts", lambda: denoiser(sample, 50)),
        ):
            for _ in range(3):
                fn()
            with profile() as prof:
                for _ in range(steps):
                    fn()
            total = sum(e.self_cpu_time_total for e in prof.key_averages()) / steps / 1e3
            lines += [
                f"### {name}: {total:.2f} ms self CPU per step ({steps} steps profiled)",
                "",
                "```",
                prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=8),
                "```",
                "",
            ]
    dp = dp_policy().eval()
    dp_obs, obs = (
        observation([IMAGE], 1),
        observation([KEY_OF[m] for m in EXPERTS[3]], 1),
    )
    dp_obs["observation.images"] = dp_obs[IMAGE].unsqueeze(2)
    model = policy.ema_model

    def hemidiff_encode():
        conds, available = model.encode(obs)
        return model.router(conds, available)

    with torch.no_grad():
        times = interleaved(
            {
                "DP encoder (1 RGB camera)": lambda: dp.diffusion._prepare_global_conditioning(dp_obs),
                "HemiDiff 3 encoders + router": hemidiff_encode,
            },
            20,
            3,
        )
    lines += ["### Per-chunk conditioning, median ms of 20 interleaved calls", ""]
    lines += [f"- {k}: {statistics.median(v) * 1e3:.1f} ms" for k, v in times.items()] + [""]
    lines += [
        "### One 256-channel kernel-5 convolution (T = 4) of 3 experts, median us of 200 interleaved calls",
        "",
    ]
    weight, bias, x = (
        torch.randn(3, 256, 256, 5),
        torch.randn(3, 256),
        torch.randn(3, 1, 256, 4),
    )
    conv = torch.func.vmap(lambda w, b, xx: torch.nn.functional.conv1d(xx, w, b, padding=2))
    matmul = weight.reshape(3, 256, -1).transpose(1, 2)

    def unfold_bmm():
        cols = torch.nn.functional.pad(x, (2, 2)).unfold(-1, 5, 1).permute(0, 1, 3, 2, 4).reshape(3, 4, -1)
        return torch.baddbmm(bias[:, None], cols, matmul)

    with torch.no_grad():
        times = interleaved(
            {
                "loop of conv1d": lambda: [
                    torch.nn.functional.conv1d(x[i], weight[i], bias[i], padding=2) for i in range(3)
                ],
                "vmap(conv1d) (grouped conv)": lambda: conv(weight, bias, x),
                "unfold + baddbmm (ExpertEnsemble)": unfold_bmm,
            },
            200,
            20,
        )
    lines += [f"- {k}: {statistics.median(v) * 1e6:.0f} us" for k, v in times.items()]
    return "\n".join(lines)


def inference_section(result: dict, prov: dict, settings: dict) -> dict:
    """One row per variant, one column per schedule: median ms per chunk (ratio to DP at that schedule)."""
    rows = {}
    for key, cell in result["inference"].items():
        name, schedule = key.split("|")
        row = rows.setdefault(name, {"variant": name, "cells": {}})
        row["cells"][schedule] = cell
        row[f"{schedule}_ms"], row[f"{schedule}_ratio"] = 1e3 * cell["median"], cell["ratio_to_dp"]
    columns = [schema.column("variant")] + [
        schema.column(f"{s}_ms", s, "{" + s + "_ms:.0f} ({" + s + "_ratio:.2f}x DP)") for s in settings["schedules"]]
    ratios = ", ".join(f"{n} {v:.1f}x" for n, v in result["ddpm_over_ddim"].items())
    notes = [f"DDPM-100 / DDIM-k per chunk: {ratios}"] * bool(ratios) + ["Checks: " + json.dumps(result["meta"])]
    return schema.section("inference", "Inference, ms per action chunk (batch 1)", columns, list(rows.values()),
                          provenance=prov, settings=settings, notes=notes,
                          extra={"ddpm_over_ddim": result["ddpm_over_ddim"], "checks": result["meta"]})


def training_section(result: dict, prov: dict, settings: dict) -> dict:
    rows = [{"variant": name, **r} for name, r in result["training"].items()]
    columns = [schema.column("variant"), schema.column("samples_per_s", "samples/s", "{samples_per_s:.1f}"),
               schema.column("ratio_to_dp", "ratio to DP", "{ratio_to_dp:.2f}"), schema.column("target", "target 1/N")]
    return schema.section(
        "training", f"Training, samples/s (batch {settings['train_batch']}, forward + backward + AdamW step, + EMA for "
        "HemiDiff)", columns, rows, provenance=prov, settings=settings)


def quality_section(quality: dict, prov: dict, settings: dict) -> dict:
    rows = [{"schedule": s, **q} for s, q in quality.items()]
    columns = [schema.column("schedule"), schema.column("to_dataset", "MSE to the dataset's actions", "{to_dataset:.3f}"),
               schema.column("to_ddpm100", "MSE to the DDPM-100 chunk", "{to_ddpm100:.3f}")]
    return schema.section(
        "quality", "Open-loop action error of DDIM-k vs DDPM-100 on a trained checkpoint", columns, rows,
        provenance=prov, settings=settings,
        description="Mean squared error of the executed actions (normalised units) over dataset frames, the same "
        "initial noise for every schedule.")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--quick",
        action="store_true",
        help="20 runs, 2 warm-up rounds, 20 training steps",
    )
    parser.add_argument("--runs", type=int, default=30)
    parser.add_argument("--warmup", type=int, default=3)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--train-batch", type=int, default=8)
    parser.add_argument("--schedules", nargs="+", default=list(SCHEDULES), choices=list(SCHEDULES))
    parser.add_argument(
        "--only",
        help="regular expression: time only the inference variants 'name|schedule' it matches",
    )
    parser.add_argument("--no-train", action="store_true")
    parser.add_argument(
        "--compile",
        action="store_true",
        help="add a torch.compile'd 3-expert batched variant",
    )
    parser.add_argument(
        "--checkpoint",
        help="trained HemiDiff checkpoint: measure DDIM-k quality vs DDPM-100",
    )
    parser.add_argument("--dataset", help="LeRobot dataset (repo id or local root) for --checkpoint")
    parser.add_argument("--quality-samples", type=int, default=64)
    parser.add_argument(
        "--profile",
        type=int,
        metavar="STEPS",
        help="only print torch.profiler tables of STEPS steps",
    )
    args, run = schema.start(parser, SUITE, argv)
    if args.quick:
        args.runs, args.warmup = 20, 2
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    if args.profile:
        print(profile_steps(args.profile))
        return
    if args.checkpoint:
        if not args.dataset:
            parser.error("--checkpoint needs --dataset")
        quality = checkpoint_quality(args.checkpoint, args.dataset, args.quality_samples, args.schedules)
        settings = {"checkpoint": args.checkpoint, "dataset": args.dataset, "samples": args.quality_samples,
                    "threads": args.threads}
        schema.merge(args.results, SUITE, TITLE, quality_section(quality, run.finish(), settings))
        return

    settings = {"threads": args.threads, "runs": args.runs, "warmup": args.warmup, "schedules": args.schedules,
                "train_batch": args.train_batch}
    result = {}
    variants, result["meta"] = inference_variants(args.schedules, args.compile)
    if args.only:
        variants = {k: v for k, v in variants.items() if re.search(args.only, k)}
    times = interleaved(variants, args.runs, args.warmup)
    result["inference"] = {}
    for name, samples in times.items():
        dp = statistics.median(times[f"dp|{name.split('|')[1]}"])
        result["inference"][name] = {
            **summary(samples),
            "ratio_to_dp": statistics.median(samples) / dp,
        }
    if "DDPM-100" in args.schedules:
        result["ddpm_over_ddim"] = {
            f"{name.split('|')[0]} {s}": result["inference"][name]["median"]
            / result["inference"][f"{name.split('|')[0]}|{s}"]["median"]
            for name in result["inference"]
            if name.endswith("|DDPM-100")
            for s in args.schedules
            if s != "DDPM-100" and f"{name.split('|')[0]}|{s}" in result["inference"]
        }
    else:
        result["ddpm_over_ddim"] = {}
    result["training"] = {}
    if not args.no_train:
        train_times = interleaved(training_variants(args.train_batch), args.runs, args.warmup)
        dp_rate = args.train_batch / statistics.median(train_times["dp"])
        for name, samples in train_times.items():
            rate = args.train_batch / statistics.median(samples)
            row = {
                **summary(samples),
                "samples_per_s": rate,
                "ratio_to_dp": rate / dp_rate,
            }
            if name != "dp":
                row["target"] = f">= 1/{name.split('-')[1]} = {1 / int(name.split('-')[1]):.2f}"
            result["training"][name] = row
    prov = run.finish()
    sections = [inference_section(result, prov, settings)]
    if result["training"]:
        sections.append(training_section(result, prov, settings))
    schema.merge(args.results, SUITE, TITLE, *sections)


if __name__ == "__main__":
    main()
