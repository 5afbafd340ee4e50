"""Training speed of every config a user or a campaign trains, as shipped: the main job, the `cpu` protocol's
HemiDiff, LeRobot diffusion-RGB and Feature Concat, and `aloha_cpu`'s HemiDiff, LeRobot diffusion and ACT.

Run from the repository root, alone (about 15 minutes on the project's 2-core CPU):

    MUJOCO_GL=egl .venv/bin/python -m benchmarks.shipped_training_speed --workdir runs/shipped_training_speed
    MUJOCO_GL=egl .venv/bin/python -m benchmarks.shipped_training_speed --workdir /tmp/s --steps 4 --log-freq 2 \
        --repeats 1 --only 'main job' --results /tmp/s

For each config:
1. a few scripted demos recorded the way its campaign records them (the main job's `hemidiff-demos` call, the
   `cpu` protocol's `cells.demos`, `aloha_cpu`'s `benchmarks.aloha.demos`), kept in the workdir and reused;
2. `lerobot-train` with the config's own flags (its batch, loader workers and policy) for `--steps` steps: ms per
   step (wall time between its log lines, first window skipped) split into its own `data_s` and `updt_s` meters;
3. in this process, the same `TrainPipelineConfig` (parsed by LeRobot's own parser from the same flags), dataset,
   policy, pre-processor and optimizer: the FLOPs of one forward + backward (`torch.utils.flop_counter`), the
   median ms of a whole update (forward, backward, gradient clipping, optimizer step, the policy's `update()`) in
   fp32, and the same update with each candidate speed-up: channels-last weights, a fused AdamW (for an Adam(W)
   optimizer), and bf16 autocast where oneDNN runs bf16 natively on this CPU
   (`modeling_hemidiff.native_cpu_bf16`; elsewhere it is emulated: timed once with `--emulated-bf16`).
   `matmul share` = GFLOP per step / the fp32 update's seconds / the fp32 1024^2 matmul rate of this run.

Writes the section `shipped_configs` of `benchmarks/results/training_speed/` (`results.json`, `report.md`).
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from benchmarks import aloha, runner, schema
from benchmarks.reproduce import cells
from benchmarks.reproduce.__main__ import load_protocol
from benchmarks.training_speed import SUITE, TITLE, logged_meters, matmul_gflops
from lerobot_hemidiff.modeling_hemidiff import native_cpu_bf16
from lerobot_hemidiff.workflows.main_job import CONFIG_DIR, MainJob, MainJobOptions, demo_command

COLUMNS = [
    schema.column("name", "config"), schema.column("batch_size", "batch"),
    schema.column("gflop_per_step", "GFLOP/step", "{gflop_per_step:.1f}"),
    schema.column("ms_per_step", "lerobot-train ms/step", "{ms_per_step:.0f}"),
    schema.column("data_ms", "data ms", "{data_ms:.0f}"), schema.column("update_ms", "update ms", "{update_ms:.0f}"),
    schema.column("fp32_ms", "in-process fp32 update ms", "{fp32_ms:.0f}"),
    schema.column("matmul_share", "matmul share", "{matmul_share:.0%}"),
    schema.column("channels_last_ms", "channels-last ms", "{channels_last_ms:.0f}"),
    schema.column("fused_adamw_ms", "fused AdamW ms", "{fused_adamw_ms:.0f}"),
    schema.column("bf16_ms", "bf16 autocast ms", "{bf16_ms:.0f}"),
]


@dataclass(frozen=True)
class Shipped:
    """One shipped training config: where its demos come from and its lerobot-train flags."""

    name: str
    campaign: str  # "main job", or the protocol name (benchmarks/protocols/<name>.json)
    method: str | None = None  # the protocol's method


SHIPPED = (
    Shipped("main job", "main job"),
    Shipped("cpu: HemiDiff", "cpu", "hemidiff"),
    Shipped("cpu: LeRobot diffusion-RGB", "cpu", "diffusion"),
    Shipped("cpu: Feature Concat", "cpu", "feature_concat"),
    Shipped("aloha_cpu: HemiDiff", "aloha_cpu", "hemidiff"),
    Shipped("aloha_cpu: LeRobot diffusion", "aloha_cpu", "diffusion"),
    Shipped("aloha_cpu: LeRobot ACT", "aloha_cpu", "act"),
)


def demos_and_flags(config: Shipped, work: Path, episodes: int) -> tuple[Path, list[str]]:
    """The config's demos (recorded once in `work`) and its lerobot-train flags, as its campaign makes them."""
    if config.campaign == "main job":
        job = MainJob(MainJobOptions(workdir=work / "main_job", episodes=episodes))
        runner.run(demo_command(job, job.data_dir), log=work / "logs" / "demos_main_job.log")
        return job.data_dir, [f"--config_path={CONFIG_DIR / 'train.json'}"]
    if config.campaign.startswith("aloha"):
        _, protocol = aloha.load_protocol(config.campaign)
        probe = {**protocol, "demos": {**protocol["demos"], "episodes": episodes}}
        data = aloha.demos(work, probe, protocol["tasks"][0])
        return data, [f"--config_path={cells.ROOT / protocol['configs'][config.method]}"]
    protocol, _ = load_protocol(config.campaign)  # (protocol, name)
    data = cells.demos(work, protocol, protocol["tasks"][0], protocol["difficulty"], episodes)
    return data, cells.policy_flags(protocol, config.method, protocol["steps"])


def dataset_flags(data: Path) -> list[str]:
    return [f"--dataset.repo_id=local/{data.name}", f"--dataset.root={data}", "--policy.device=cpu",
            "--policy.push_to_hub=false", "--wandb.enable=false"]


def train_run(config: Shipped, data: Path, flags: list[str], args, work: Path) -> dict:
    """lerobot-train for `args.steps` steps with the config's flags; its meters averaged after the first window."""
    out = work / "train" / re.sub(r"[^a-z0-9]+", "_", config.name.lower())
    cmd = [runner.BIN / "lerobot-train", *flags, *dataset_flags(data), f"--steps={args.steps}",
           f"--log_freq={args.log_freq}", "--save_checkpoint=false", f"--output_dir={out}"]
    meters, _ = logged_meters(cmd, out.with_suffix(".log"), args.log_freq)
    return meters


def parsed(flags: list[str]):
    """The TrainPipelineConfig lerobot-train builds from `flags` (LeRobot's own parser and validation)."""
    from lerobot.configs import parser
    from lerobot.configs.train import TrainPipelineConfig

    def build(cfg):
        cfg.validate()
        return cfg

    build.__annotations__["cfg"] = TrainPipelineConfig  # parser.wrap reads the type from it (not a string)
    build = parser.wrap()(build)
    argv, sys.argv = sys.argv, ["lerobot-train", *flags]
    try:
        return build()
    finally:
        sys.argv = argv


def update_costs(flags: list[str], repeats: int, emulated_bf16: bool = False) -> dict:
    """FLOPs and ms of the config's update step on one real batch, fp32 and with each candidate speed-up (bf16 where
    it is native, or once, emulated, with `emulated_bf16`)."""
    import torch
    from lerobot.datasets.factory import make_dataset
    from lerobot.optim.factory import make_optimizer_and_scheduler
    from lerobot.policies.factory import make_policy, make_pre_post_processors
    from torch.utils.flop_counter import FlopCounterMode

    torch.manual_seed(0)
    cfg = parsed(flags)
    dataset = make_dataset(cfg)
    policy = make_policy(cfg.policy, ds_meta=dataset.meta).train()
    preprocess, _ = make_pre_post_processors(cfg.policy, dataset_stats=dataset.meta.stats)
    loader = torch.utils.data.DataLoader(dataset, batch_size=cfg.batch_size, shuffle=True,
                                         generator=torch.Generator().manual_seed(0))
    batch = preprocess(next(iter(loader)))
    optimizer, _ = make_optimizer_and_scheduler(cfg, policy)

    def step(optimizer, bf16: bool) -> None:
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            loss, _ = policy.forward(batch)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), cfg.optimizer.grad_clip_norm)
        optimizer.step()
        optimizer.zero_grad()
        if hasattr(policy, "update"):
            policy.update()

    with FlopCounterMode(display=False) as counter:
        loss, _ = policy.forward(batch)
        loss.backward()
    optimizer.zero_grad()
    # variant -> (optimizer, bf16 autocast, memory format of the weights)
    variants = {"fp32_ms": (optimizer, False, torch.contiguous_format),
                "channels_last_ms": (optimizer, False, torch.channels_last)}
    if isinstance(optimizer, torch.optim.Adam | torch.optim.AdamW):
        groups = [{**g, "foreach": False, "fused": True} for g in optimizer.param_groups]
        variants["fused_adamw_ms"] = (type(optimizer)(groups, fused=True), False, torch.contiguous_format)
    if native_cpu_bf16() or emulated_bf16:
        variants["bf16_ms"] = (optimizer, True, torch.contiguous_format)
    times = {name: [] for name in variants}
    rounds = repeats if native_cpu_bf16() or not emulated_bf16 else 1
    for timed in range(1 + rounds):  # round 0 warms every variant up; then one timed step each, round-robin
        for name, (opt, bf16, memory_format) in variants.items():
            if name == "bf16_ms" and not native_cpu_bf16() and timed == 0:
                continue  # emulated bf16: one timed step, no warm-up
            policy.to(memory_format=memory_format)
            start = time.perf_counter()
            step(opt, bf16)
            times[name].append(time.perf_counter() - start)
    row = {"batch_size": cfg.batch_size, "gflop_per_step": counter.get_total_flops() / 1e9,
           "optimizer": type(optimizer).__name__}
    for name, measured in times.items():
        kept = measured[1:] if len(measured) > 1 else measured
        row[name] = 1e3 * sorted(kept)[len(kept) // 2]
    return row


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workdir", type=Path, default=Path("runs/shipped_training_speed"))
    parser.add_argument("--episodes", type=int, default=4, help="scripted demos per dataset")
    parser.add_argument("--steps", type=int, default=30, help="lerobot-train steps per config")
    parser.add_argument("--log-freq", type=int, default=10, help="lerobot-train logging window (steps)")
    parser.add_argument("--repeats", type=int, default=5, help="timed in-process updates per variant")
    parser.add_argument("--emulated-bf16", action="store_true",
                        help="on a CPU without native bf16, time one bf16 autocast update per config anyway")
    parser.add_argument("--only", default="", help="regex: measure only the configs whose name matches")
    args, run = schema.start(parser, SUITE, argv, module="shipped_training_speed")
    import torch

    work = args.workdir.resolve()
    settings = {"steps": args.steps, "log_freq": args.log_freq, "repeats": args.repeats, "episodes": args.episodes,
                "threads": torch.get_num_threads(), "cpu_capability": torch.backends.cpu.get_cpu_capability(),
                "native_bf16": native_cpu_bf16(), "matmul_gflops": matmul_gflops()}
    rows = []
    for config in SHIPPED:
        if args.only and not re.search(args.only, config.name):
            continue
        data, flags = demos_and_flags(config, work, args.episodes)
        row = {"name": config.name, **train_run(config, data, flags, args, work),
               **update_costs([*flags, *dataset_flags(data)], args.repeats, args.emulated_bf16)}
        row["matmul_share"] = row["gflop_per_step"] / (row["fp32_ms"] / 1e3) / settings["matmul_gflops"]
        rows.append(row)
        print(json.dumps(row), flush=True)
    settings["matmul_gflops_after"] = matmul_gflops()
    section = schema.section(
        "shipped_configs", "Every shipped training config, as shipped", COLUMNS, rows, provenance=run.finish(),
        settings=settings,
        description=f"Each config's own batch and policy on {args.episodes} scripted demos recorded as its campaign "
        f"records them; lerobot-train for {args.steps} steps (first {args.log_freq} skipped): ms/step and its own "
        "data / update meters. In process: GFLOP of one forward + backward, the median of "
        f"{args.repeats} whole updates (forward, backward, clipping, optimizer, EMA) in fp32 and with each "
        "candidate speed-up, timed in turn after one warm-up each; `matmul share` = GFLOP/step / fp32 update s / "
        "this run's fp32 1024^2 matmul rate "
        f"({settings['matmul_gflops']:.0f} GFLOP/s before, {settings['matmul_gflops_after']:.0f} after). bf16: "
        "median of the same repeats where oneDNN runs it natively (`native_bf16` in the settings); elsewhere one "
        "update, emulated, with `--emulated-bf16`, or not timed.")
    schema.merge(args.results, SUITE, TITLE, section)


if __name__ == "__main__":
    main()
