"""HemiDiff inference latency per action chunk and training throughput, side by side with lerobot's DiffusionPolicy.

    .venv/bin/python -m benchmarks.latency --quick          # 20 timed runs per variant (the committed results)
    .venv/bin/python -m benchmarks.latency --runs 40 --threads 1
    .venv/bin/python -m benchmarks.latency --checkpoint PATH --dataset ROOT   # DDIM-k quality vs DDPM-100
    .venv/bin/python -m benchmarks.latency --runs 2 --warmup 1 --schedules DDIM-10 --train-batch 2 --results /tmp/l

Times the policies' own public methods in one process: every variant is built first, warmed up, then timed
interleaved (A B C A B C ...); medians are reported with `os.getloadavg()` before and after. Observations: one 96x128
RGB camera, 512-point cloud, 16x16x4 tactile pads, 512-point semantic cloud (3 + 3 channels), 2 observation steps,
horizon 16, U-Nets (64, 128, 256).

- `inference`: one `predict_action_chunk` call at batch 1 from the same initial noise, in ms (`select_action`
  denoises one such chunk every `n_action_steps` calls). Variants: lerobot's DiffusionPolicy (`dp`, one RGB camera);
  HemiDiffPolicy with 1 (rgb), 3 (rgb, pointcloud, tactile) or 4 (+ semantic) experts, `batched` as it samples (all
  U-Nets in one computation per step, `HemiDiffModel.ensemble`) and `loop` on the same weights with that
  ensemble's batching off (`ExpertEnsemble.batched = False`: one expert after another); `+guide`: coordination
  guidance at every reverse step through the policy's `guide_factory` (a `CoordinationGuidance` on the packaged robot
  with a synthetic reference, since the benchmark has no dataset); `batched-compiled` (`--compile`): the ensemble
  under `torch.compile`. Schedules DDPM-100, DDIM-10, DDIM-16: HemiDiff's scheduler from its config
  (`sampling.make_noise_scheduler`), DP built once per schedule from its config with the same weights.
- `training`: samples/s of one optimiser step (`forward` + backward + AdamW, + `update`, the EMA, for HemiDiff);
  HemiDiff with its experts looped (the default) and batched (`HemiDiffModel.batch_experts`).
- `quality` (`--checkpoint`): open-loop action error of DDIM-k vs DDPM-100 on a trained checkpoint.
- checks (in `inference`): max |loop - batched| action per chunk, the experts' conditioning sizes, U-Net
  parameters, and the policy's own chunk time (`last_info["chunk_seconds"]`) over the timed call.

Writes those sections of `benchmarks/results/latency/` (`results.json`, `report.md`).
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
from gym_bimanual.constants import ACTION_DIM
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig
from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy
from lerobot.utils.constants import ACTION, OBS_STATE

from benchmarks import schema
from lerobot_hemidiff.configuration_hemidiff import ExpertSpec, HemiDiffConfig
from lerobot_hemidiff.experts.ensemble import ExpertEnsemble
from lerobot_hemidiff.modalities import DEFAULT_MODALITY_KEYS, modality_keys
from lerobot_hemidiff.modeling_hemidiff import HemiDiffPolicy
from lerobot_hemidiff.sampling import make_noise_scheduler

SUITE = "latency"
TITLE = "HemiDiff latency per action chunk and training throughput, side by side with LeRobot's DiffusionPolicy"
IMAGE = "observation.images.top"
FEATURES = {
    OBS_STATE: PolicyFeature(type=FeatureType.STATE, shape=(ACTION_DIM,)),
    IMAGE: PolicyFeature(type=FeatureType.VISUAL, shape=(3, 96, 128)),
    DEFAULT_MODALITY_KEYS["pointcloud"]: PolicyFeature(type=FeatureType.STATE, shape=(512, 6)),
    DEFAULT_MODALITY_KEYS["tactile"]: PolicyFeature(type=FeatureType.STATE, shape=(16, 16, 4)),
    DEFAULT_MODALITY_KEYS["semantic"]: PolicyFeature(type=FeatureType.STATE, shape=(512, 6)),
}
"""Every observation the benchmark's policies read."""
EXPERTS = {
    1: ["rgb"],
    3: ["rgb", "pointcloud", "tactile"],
    4: ["rgb", "pointcloud", "tactile", "semantic"],
}
SCHEDULES = {
    "DDPM-100": ("DDPM", 100),
    "DDIM-10": ("DDIM", 10),
    "DDIM-16": ("DDIM", 16),
}
HORIZON = 16
ACTION_FEATURE = {ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(ACTION_DIM,))}


def keys_of(modalities: list[str]) -> list[str]:
    """The observation keys the experts of `modalities` read, the state first."""
    return [OBS_STATE, *(k for m in modalities for k in modality_keys(m, FEATURES))]


def features(keys: list[str]) -> dict[str, PolicyFeature]:
    return {k: FEATURES[k] for k in keys}


def dp_policy(schedule: str = "DDPM-100") -> DiffusionPolicy:
    """lerobot's DP: one RGB camera, HemiDiff's default U-Net sizes and horizon, sampling with `schedule`."""
    kind, steps = SCHEDULES[schedule]
    config = DiffusionConfig(
        input_features=features(keys_of(["rgb"])),
        output_features=ACTION_FEATURE,
        pretrained_backbone_weights=None,
        use_group_norm=True,
        crop_shape=None,
        horizon=HORIZON,
        n_action_steps=8,
        down_dims=(64, 128, 256),
        noise_scheduler_type=kind,
        num_inference_steps=steps,
        device="cpu",
        push_to_hub=False,
    )
    return DiffusionPolicy(config)


def hemidiff_policy(n_experts: int) -> HemiDiffPolicy:
    modalities = EXPERTS[n_experts]
    config = HemiDiffConfig(
        input_features=features(keys_of(modalities)),
        output_features=ACTION_FEATURE,
        experts=[ExpertSpec(name=m, modality=m) for m in modalities],
        horizon=HORIZON,
        coordination_lambda=0.0,  # unguided; the guided variants install their own `guide_factory`
        device="cpu",
        push_to_hub=False,
    )
    return HemiDiffPolicy(config)


def observation(keys: list[str], batch_size: int, seed: int = 0) -> dict[str, torch.Tensor]:
    """Random observations (B, 2 steps, *shape) in [-1, 1] for `keys`."""
    gen = torch.Generator().manual_seed(seed)
    return {k: torch.rand(batch_size, 2, *FEATURES[k].shape, generator=gen) * 2 - 1 for k in keys}


def schedule_switches(policy: HemiDiffPolicy, schedules: list[str]) -> dict[str, Callable[[], None]]:
    """Per schedule, a call that points the policy at it: the config's sampler fields and the scheduler
    `make_noise_scheduler` builds from them (built here, once)."""
    switches = {}
    for name in schedules:
        kind, steps = SCHEDULES[name]
        policy.config.noise_scheduler_type, policy.config.num_inference_steps = kind, steps
        scheduler = make_noise_scheduler(policy.config)

        def switch(kind=kind, steps=steps, scheduler=scheduler):
            policy.config.noise_scheduler_type, policy.config.num_inference_steps = kind, steps
            policy.noise_scheduler = scheduler

        switches[name] = switch
    return switches


def set_batched(policy: HemiDiffPolicy, batched: bool) -> None:
    """Sample with the experts' U-Nets batched (the policy's default, possible since the benchmark's experts share one
    U-Net architecture) or one after another (`ExpertEnsemble.batched` off: every step runs `ExpertEnsemble.loop`)."""
    for model in (policy.model, policy.ema_model):
        if model is not None:
            model.ensemble.batched = batched


def guide_factory() -> Callable:
    """A `guide_factory` for the policy: the coordination guide of a `CoordinationGuidance` built on the packaged
    robot from a synthetic reference (the benchmark has no dataset, so the policy's own factory would skip guidance),
    at episode step 0, every reverse step guided."""
    from gym_bimanual.robot import HOME_QPOS

    from benchmarks import synthetic_guidance
    from lerobot_hemidiff.coordination import CoordinationGuidance

    rng = np.random.default_rng(0)
    phase = np.linspace(0, 1, 60)[:, None]
    demos = [(HOME_QPOS + 0.3 * np.sin(2 * np.pi * phase + rng.uniform(0, 6, ACTION_DIM))).astype(np.float32)
             for _ in range(4)]
    energy, reference = synthetic_guidance.energy_and_reference(synthetic_guidance.kinematics(), demos)
    guidance = CoordinationGuidance(energy, reference, 1.0)

    def make(policy, batch):
        return guidance.chunk_guide(
            policy.noise_scheduler,
            policy.config.horizon,
            current_step=torch.zeros(1),
            current_action_index=policy.config.n_obs_steps - 1,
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


class Chunk:
    """One inference variant: a call of the policy's `predict_action_chunk`. A HemiDiff policy is first pointed at
    the variant's schedule (`switch`) and expert evaluation (`batched`), and its own chunk time
    (`last_info["chunk_seconds"]`) of every call is kept in `own_seconds`."""

    def __init__(self, policy, obs: dict, noise: torch.Tensor, switch: Callable[[], None] | None = None,
                 batched: bool = True):
        self.policy, self.obs, self.noise, self.switch, self.batched = policy, obs, noise, switch, batched
        self.hemidiff = isinstance(policy, HemiDiffPolicy)
        self.own_seconds: list[float] = []

    def __call__(self) -> torch.Tensor:
        if self.hemidiff:
            self.switch()
            set_batched(self.policy, self.batched)
        actions = self.policy.predict_action_chunk(self.obs, noise=self.noise)
        if self.hemidiff:
            self.own_seconds.append(self.policy.last_info["chunk_seconds"])
        return actions


def inference_variants(schedules: list[str], compile: bool) -> tuple[dict[str, Chunk], dict]:
    """The `name|schedule` variants, and the checks of the policies they time."""
    noise = torch.randn(1, HORIZON, ACTION_DIM, generator=torch.Generator().manual_seed(0))
    dps = {s: dp_policy(s).eval() for s in schedules}
    for dp in dps.values():
        dp.load_state_dict(dps[schedules[0]].state_dict())
    policies = {n: hemidiff_policy(n).eval() for n in EXPERTS}
    guided = hemidiff_policy(3).eval()
    guided.load_state_dict(policies[3].state_dict())
    guided.guide_factory = guide_factory()
    switches = {id(p): schedule_switches(p, schedules) for p in [*policies.values(), guided]}
    if compile:
        compiled = hemidiff_policy(3).eval()
        compiled.load_state_dict(policies[3].state_dict())
        for model in (compiled.model, compiled.ema_model):
            model.ensemble = ExpertEnsemble(model.experts, compile=True)
        switches[id(compiled)] = schedule_switches(compiled, schedules)
    obs = {n: observation(keys_of(EXPERTS[n]), 1) for n in EXPERTS}
    dp_obs = observation(keys_of(["rgb"]), 1)

    def chunk(policy, o, schedule, batched=True):
        return Chunk(policy, o, noise, switches[id(policy)][schedule], batched)

    variants: dict[str, Chunk] = {}
    for s in schedules:
        variants[f"dp|{s}"] = Chunk(dps[s], dp_obs, noise)
        for n, policy in policies.items():
            variants[f"hemidiff-{n}-loop|{s}"] = chunk(policy, obs[n], s, batched=False)
            variants[f"hemidiff-{n}-batched|{s}"] = chunk(policy, obs[n], s)
        if compile:
            variants[f"hemidiff-3-batched-compiled|{s}"] = chunk(compiled, obs[3], s)
        variants[f"hemidiff-3-loop+guide|{s}"] = chunk(guided, obs[3], s, batched=False)
        variants[f"hemidiff-3-batched+guide|{s}"] = chunk(guided, obs[3], s)

    meta = {}
    check = "DDIM-10" if "DDIM-10" in schedules else schedules[0]
    for n, policy in policies.items():  # the batched path reproduces the loop's actions (same noise, same weights)
        loop, batched = chunk(policy, obs[n], check, batched=False)(), chunk(policy, obs[n], check)()
        meta[f"hemidiff-{n} max |loop - batched| action ({check})"] = float((loop - batched).abs().max())
    meta["hemidiff cond dims"] = {n: p.model.ensemble.cond_dims for n, p in policies.items()}
    meta["unet parameters per expert"] = sum(p.numel() for p in policies[1].model.experts[0].unet.parameters())
    return variants, meta


def training_variants(batch_size: int) -> dict[str, Callable]:
    """One optimiser step (forward + backward + AdamW, + EMA update for HemiDiff) per call."""
    variants = {}
    gen = torch.Generator().manual_seed(0)

    def batch(keys):
        b = observation(keys, batch_size)
        b[ACTION] = torch.rand(batch_size, HORIZON, ACTION_DIM, generator=gen) * 2 - 1
        b["action_is_pad"] = torch.zeros(batch_size, HORIZON, dtype=torch.bool)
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
    variants["dp"] = step_fn(dp, batch(keys_of(["rgb"])), False)
    for n in (3, 4):
        data = batch(keys_of(EXPERTS[n]))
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
    root = dataset if Path(dataset).exists() else None
    fps = LeRobotDataset(dataset, root=root).fps
    delta = {k: [i / fps for i in policy.config.observation_delta_indices] for k in policy.config.input_features}
    delta[ACTION] = [i / fps for i in policy.config.action_delta_indices]
    data = LeRobotDataset(dataset, root=root, delta_timestamps=delta)
    indices = np.linspace(0, len(data) - 1, samples).astype(int)
    schedules = ["DDPM-100", *[s for s in schedules if s != "DDPM-100"]]
    switches = schedule_switches(policy, schedules)
    errors = {s: {"to_dataset": [], "to_ddpm100": []} for s in schedules}
    start, n_act = policy.config.n_obs_steps - 1, policy.config.n_action_steps
    for i in indices:
        item = preprocessor({k: (v.unsqueeze(0) if torch.is_tensor(v) else v) for k, v in data[int(i)].items()})
        target = item[ACTION][:, start : start + n_act]
        noise = torch.randn(1, policy.config.horizon, policy.config.action_dim,
                            generator=torch.Generator().manual_seed(int(i)))
        chunks = {}
        for s in schedules:
            switches[s]()
            chunks[s] = policy.predict_action_chunk(item, noise=noise)
        for s in schedules:
            errors[s]["to_dataset"].append(float((chunks[s] - target).pow(2).mean()))
            errors[s]["to_ddpm100"].append(float((chunks[s] - chunks["DDPM-100"]).pow(2).mean()))
    return {s: {k: statistics.mean(v) for k, v in e.items()} for s, e in errors.items()}


def profile_steps(steps: int) -> str:
    """torch.profiler tables of one denoising step: lerobot's U-Net (DP and the loop path call it per expert) vs
    the 3-expert ensemble's chunk step; the per-chunk conditioning of both policies; one convolution three ways."""
    from torch.profiler import profile

    policy = hemidiff_policy(3).eval()
    ensemble = policy.ema_model.ensemble
    unet = policy.ema_model.experts[0].unet
    conds = [torch.randn(1, d) for d in ensemble.cond_dims]
    sample, t = torch.randn(1, HORIZON, ACTION_DIM), torch.tensor([50])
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
    dp_encoder = dp_policy().eval().diffusion.rgb_encoder  # one camera: one encoder, or a list of one per camera
    dp_encoder = dp_encoder[0] if isinstance(dp_encoder, torch.nn.ModuleList) else dp_encoder
    images = observation([IMAGE], 1)[IMAGE].flatten(0, 1)  # (B x 2 observation steps, 3, H, W)
    obs, model = observation(keys_of(EXPERTS[3]), 1), policy.ema_model

    def hemidiff_encode():
        conds, available = model.encode(obs)
        return model.router(conds, available)

    with torch.no_grad():
        times = interleaved(
            {
                "DP RGB encoder (1 camera, 2 observation steps)": lambda: dp_encoder(images),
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


def inference_result(times: dict[str, list[float]], schedules: list[str]) -> dict:
    """Per variant its timing summary and ratio to DP at its schedule (`inference`); DDPM-100 over DDIM-k per row
    that has both (`ddpm_over_ddim`)."""
    inference = {}
    for name, samples in times.items():
        dp = statistics.median(times[f"dp|{name.split('|')[1]}"])
        inference[name] = {**summary(samples), "ratio_to_dp": statistics.median(samples) / dp}
    ddpm_over_ddim = {}
    if "DDPM-100" in schedules:
        ddpm_over_ddim = {
            f"{name.split('|')[0]} {s}": inference[name]["median"] / inference[f"{name.split('|')[0]}|{s}"]["median"]
            for name in inference
            if name.endswith("|DDPM-100")
            for s in schedules
            if s != "DDPM-100" and f"{name.split('|')[0]}|{s}" in inference
        }
    return {"inference": inference, "ddpm_over_ddim": ddpm_over_ddim}


def own_time_check(timed: dict[str, Chunk], times: dict[str, list[float]]) -> dict:
    """The HemiDiff policy's own chunk time over the benchmark's timed call: the lowest and the highest, over the
    HemiDiff variants, of median(`last_info["chunk_seconds"]`) / median(timed call)."""
    ratios = [statistics.median(v.own_seconds[-len(times[k]):]) / statistics.median(times[k])
              for k, v in timed.items() if v.hemidiff]
    if not ratios:
        return {}
    return {"hemidiff last_info chunk_seconds / timed call (min, max over variants)":
            [round(min(ratios), 3), round(max(ratios), 3)]}


def training_result(train_times: dict[str, list[float]], batch_size: int) -> dict:
    dp_rate = batch_size / statistics.median(train_times["dp"])
    training = {}
    for name, samples in train_times.items():
        rate = batch_size / statistics.median(samples)
        row = {**summary(samples), "samples_per_s": rate, "ratio_to_dp": rate / dp_rate}
        if name != "dp":
            n = int(name.split("-")[1])
            row["target"] = f">= 1/{n} = {1 / n:.2f}"
        training[name] = row
    return training


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="20 runs, 2 warm-up rounds, 20 training steps")
    parser.add_argument("--runs", type=int, default=30)
    parser.add_argument("--warmup", type=int, default=3)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--train-batch", type=int, default=8)
    parser.add_argument("--schedules", nargs="+", default=list(SCHEDULES), choices=list(SCHEDULES))
    parser.add_argument("--only", help="regular expression: time only the inference variants 'name|schedule' it "
                        "matches")
    parser.add_argument("--no-train", action="store_true")
    parser.add_argument("--compile", action="store_true", help="add a torch.compile'd 3-expert batched variant")
    parser.add_argument("--checkpoint", help="trained HemiDiff checkpoint: measure DDIM-k quality vs DDPM-100")
    parser.add_argument("--dataset", help="LeRobot dataset (repo id or local root) for --checkpoint")
    parser.add_argument("--quality-samples", type=int, default=64)
    parser.add_argument("--profile", type=int, metavar="STEPS", help="only print torch.profiler tables of STEPS steps")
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
    variants, meta = inference_variants(args.schedules, args.compile)
    timed = {k: v for k, v in variants.items() if not args.only or re.search(args.only, k)}
    times = interleaved(timed, args.runs, args.warmup)
    result = inference_result(times, args.schedules)
    result["meta"] = {**meta, **own_time_check(timed, times)}
    result["training"] = {}
    if not args.no_train:
        train_times = interleaved(training_variants(args.train_batch), args.runs, args.warmup)
        result["training"] = training_result(train_times, args.train_batch)
    prov = run.finish()
    sections = [inference_section(result, prov, settings)]
    if result["training"]:
        sections.append(training_section(result, prov, settings))
    schema.merge(args.results, SUITE, TITLE, *sections)


if __name__ == "__main__":
    main()
