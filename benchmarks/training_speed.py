"""Training speed, side by side in one run: samples/s and ms per step split into data and compute, with each step's
FLOP floor, for LeRobot's `diffusion` and HemiDiff (1 tactile expert; 3 experts: camera, point cloud, tactile; 1
point-cloud expert on a dense cloud, with and without DP3's crop + farthest-point sampling).

Run from the repository root (about 20 minutes on the project's 2-core CPU):

    MUJOCO_GL=egl .venv/bin/python -m benchmarks.training_speed --workdir runs/training_speed
    MUJOCO_GL=egl .venv/bin/python -m benchmarks.training_speed --workdir /tmp/t --tactile-episodes 2 \
        --camera-episodes 2 --steps 4 --log-freq 2 --batch-size 4 --repeats 1 --only 'main process$' --results /tmp/t

1. Records three LiftTray datasets with `hemidiff-demos` (kept in the workdir and reused): the main job's (state +
   16x16x4 tactile, `--tactile-episodes`), a 3-modality one (one 96x128 `top` camera, 128-point cloud, tactile) and a
   dense-cloud one (a 2048-point cloud, the size of cloud a DP3 expert samples from; `--camera-episodes` each).
2. Runs `lerobot-train` for `--steps` steps per configuration (one after another, nothing else running) and reads
   its own `data_s` / `updt_s` meters and loss, skipping the first logging window (start-up); `ms/step` is the wall
   time between the log lines, so it includes everything the loop does. The loader is LeRobot's (`stock`,
   `HEMIDIFF_FAST_DATASET=0`) or this project's (`fast`).
3. Measures the update alone in this process at batch 64 (fp32 vs bf16 autocast; looped vs batched experts) and
   counts its FLOPs (`torch.utils.flop_counter`, forward + backward); the floor is FLOPs / the fp32 matmul rate this
   CPU reaches with the same threads. Batched experts: `HemiDiffModel.batch_experts`; bf16 on the RGB encoders only:
   autocast entered and left by forward hooks on each `RgbEncoder`.

Writes the sections `runs` and `updates` of `benchmarks/results/training_speed/` (`results.json`, `report.md`).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import time
from pathlib import Path

from gym_bimanual.constants import WORKSPACE_BOX

from benchmarks import runner, schema
from lerobot_hemidiff.modeling_hemidiff import native_cpu_bf16
from lerobot_hemidiff.workflows.main_job import MainJob, MainJobOptions

MAIN_JOB = MainJob(MainJobOptions())
"""The main job's settings (the packaged train.json and eval.json): its difficulty and point-cloud crop, if any."""
SUITE = "training_speed"
TITLE = "Training speed: LeRobot diffusion and HemiDiff, stock vs fast dataset reader"
RUN_COLUMNS = [
    schema.column("name", "run"), schema.column("dataset"), schema.column("loader"),
    schema.column("num_workers", "workers"), schema.column("ms_per_step", "ms/step", "{ms_per_step:.0f}"),
    schema.column("samples_per_s", "samples/s", "{samples_per_s:.0f}"), schema.column("data_ms", "data ms", "{data_ms:.0f}"),
    schema.column("update_ms", "update ms", "{update_ms:.0f}"), schema.column("data_share", "data share", "{data_share:.0%}"),
    schema.column("loss_last_window", "loss", "{loss_last_window:.3f}"),
]
UPDATE_COLUMNS = [
    schema.column("policy"), schema.column("gflop_per_step", "GFLOP/step", "{gflop_per_step:.1f}"),
    schema.column("floor_ms", "floor ms", "{floor_ms:.0f}"), schema.column("fp32_loop_ms", "fp32 looped ms", "{fp32_loop_ms:.0f}"),
    schema.column("fp32_batched_ms", "fp32 batched experts ms", "{fp32_batched_ms:.0f}"),
    schema.column("bf16_loop_ms", "bf16 autocast ms", "{bf16_loop_ms:.0f}"),
    schema.column("bf16_rgb_encoder_only_ms", "bf16 RGB encoder only ms", "{bf16_rgb_encoder_only_ms:.0f}"),
    schema.column("fp32_channels_last_ms", "fp32 channels-last ms", "{fp32_channels_last_ms:.0f}"),
]
UNET = "[64,128,256]"
DENSE_POINTS = 2048
"""Points per cloud of the dense-cloud dataset."""
DP3_EXPERT = {"name": "pointcloud", "modality": "pointcloud", "point_channels": "xyz",
              "workspace_box": MAIN_JOB.workspace_box or [list(c) for c in WORKSPACE_BOX], "num_points": 512}
"""The DP3-style point-cloud expert: the demos' own crop box (so every point is kept; the cost does not depend on
it), 512 points by farthest-point sampling, xyz only."""
DATASETS = {
    "tactile": ["--modalities", "tactile", "--num-points", "128"],
    "camera+cloud+tactile": ["--modalities", "rgb", "pointcloud", "tactile", "--cameras", "top", "--image-size",
                             "96", "128", "--num-points", "128"],
    "dense cloud": ["--modalities", "pointcloud", "--num-points", str(DENSE_POINTS)],
}
HEMIDIFF = ["--policy.type=hemidiff", f"--policy.down_dims={UNET}"]
DIFFUSION = [
    "--policy.type=diffusion", f"--policy.down_dims={UNET}", "--policy.n_obs_steps=2", "--policy.horizon=16",
    "--policy.n_action_steps=8", "--policy.pretrained_backbone_weights=null", "--policy.use_group_norm=true",
    "--policy.crop_shape=[84,112]",
]
RUNS = {
    # name: (dataset, loader, loader workers, policy flags)
    "diffusion, camera, stock loader": ("camera+cloud+tactile", "stock", 2, DIFFUSION),
    "diffusion, camera, fast loader": ("camera+cloud+tactile", "fast", 0, DIFFUSION),
    "hemidiff 1 tactile expert, stock loader (previous main job)": (
        "tactile", "stock", 2, [*HEMIDIFF, "--policy.modalities=[tactile]"]),
    "hemidiff 1 tactile expert, fast loader, 2 workers": (
        "tactile", "fast", 2, [*HEMIDIFF, "--policy.modalities=[tactile]"]),
    "hemidiff 1 tactile expert, fast loader, main process": (
        "tactile", "fast", 0, [*HEMIDIFF, "--policy.modalities=[tactile]"]),
    "hemidiff 1 tactile expert, fast loader, main process, bf16": (
        "tactile", "fast", 0, [*HEMIDIFF, "--policy.modalities=[tactile]", "--policy.use_amp=true"]),
    "hemidiff 3 experts, stock loader": (
        "camera+cloud+tactile", "stock", 2, [*HEMIDIFF, "--policy.modalities=[rgb,pointcloud,tactile]"]),
    "hemidiff 3 experts, fast loader, main process": (
        "camera+cloud+tactile", "fast", 0, [*HEMIDIFF, "--policy.modalities=[rgb,pointcloud,tactile]"]),
    "hemidiff 3 experts, fast loader, main process, bf16": (
        "camera+cloud+tactile", "fast", 0,
        [*HEMIDIFF, "--policy.modalities=[rgb,pointcloud,tactile]", "--policy.use_amp=true"]),
    f"hemidiff 1 point-cloud expert, all {DENSE_POINTS} points, fast loader, main process": (
        "dense cloud", "fast", 0, [*HEMIDIFF, "--policy.modalities=[pointcloud]"]),
    f"hemidiff 1 DP3 point-cloud expert, {DENSE_POINTS} -> 512 points, fast loader, main process": (
        "dense cloud", "fast", 0, [*HEMIDIFF, f"--policy.experts={json.dumps([DP3_EXPERT])}"]),
}
LOG_LINE = re.compile(r"step:(\S+) .*?loss:([\d.]+) .*?updt_s:([\d.]+) data_s:([\d.]+)")


def record_dataset(root: Path, flags: list[str], episodes: int) -> None:
    runner.run([runner.BIN / "hemidiff-demos", "--task", "LiftTray-v0", "--episodes", episodes, "--root", root,
                "--difficulty", MAIN_JOB.difficulty, "--seed", "0", *MAIN_JOB.crop_flags(), *flags])


def logged_meters(cmd: list, log: Path, log_freq: int, env: dict | None = None) -> tuple[dict, runner.Finished]:
    """Run lerobot-train `cmd` (logging every `log_freq` steps); its ms per step (wall time between its log lines) and
    its own data / update meters averaged over every logging window after the first (start-up), and the last
    window's loss."""
    windows = []

    def meters(line: str, now: float) -> None:
        if match := LOG_LINE.search(line):
            windows.append((now, *map(float, match.groups()[1:])))

    done = runner.run(cmd, log=log, env=env, on_line=meters)
    if len(windows) < 2:
        raise RuntimeError(f"fewer than 2 logging windows in lerobot-train's output ({log}):\n{''.join(done.tail)}")
    later = windows[1:]
    return {"ms_per_step": 1e3 * (later[-1][0] - windows[0][0]) / (log_freq * len(later)),
            "data_ms": 1e3 * sum(w[3] for w in later) / len(later),
            "update_ms": 1e3 * sum(w[2] for w in later) / len(later), "loss_last_window": later[-1][1]}, done


def train_run(name: str, root: Path, loader: str, workers: int, flags: list[str], args, work: Path) -> dict:
    """One lerobot-train run; the meters of every logging window after the first, averaged."""
    out = work / "train" / re.sub(r"[^a-z0-9]+", "_", name.lower())
    cmd = [
        runner.BIN / "lerobot-train", f"--dataset.repo_id=local/{root.name}", f"--dataset.root={root}",
        "--policy.push_to_hub=false", "--policy.device=cpu", f"--steps={args.steps}",
        f"--batch_size={args.batch_size}", f"--log_freq={args.log_freq}", f"--save_freq={10 * args.steps}",
        "--save_checkpoint=false", f"--num_workers={workers}", "--seed=0", f"--output_dir={out}",
        "--wandb.enable=false", *flags,
    ]
    meters, done = logged_meters(cmd, out.with_suffix(".log"), args.log_freq,
                                 env={"HEMIDIFF_FAST_DATASET": "1" if loader == "fast" else "0"})
    return {"name": name, "dataset": root.name, "loader": loader, "num_workers": workers, "flags": flags, **meters,
            "samples_per_s": args.batch_size / meters["ms_per_step"] * 1e3, "wall_s": done.seconds}


def update_costs(roots: dict[str, Path], batch_size: int, repeats: int) -> list[dict]:
    """ms per update step (forward + backward + AdamW) at `batch_size` on real batches, and its FLOPs."""
    import torch
    from lerobot.configs.types import FeatureType
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.policies.factory import make_policy, make_pre_post_processors
    from lerobot.utils.feature_utils import dataset_to_policy_features
    from torch.utils.flop_counter import FlopCounterMode

    from lerobot_hemidiff import ExpertSpec, HemiDiffConfig
    from lerobot_hemidiff.encoders.rgb import RgbEncoder

    def policy_and_batch(root: Path, experts: dict):
        meta = LeRobotDataset("local/x", root=root).meta
        features = dataset_to_policy_features(meta.features)
        config = HemiDiffConfig(device="cpu", down_dims=(64, 128, 256), push_to_hub=False, **experts)
        config.input_features = {k: f for k, f in features.items() if f.type is not FeatureType.ACTION}
        config.output_features = {k: f for k, f in features.items() if f.type is FeatureType.ACTION}
        delta = {k: [i / meta.fps for i in config.observation_delta_indices] for k in config.input_features}
        dataset = LeRobotDataset("local/x", root=root, delta_timestamps=delta | {
            "action": [i / meta.fps for i in config.action_delta_indices]})
        loader = torch.utils.data.DataLoader(dataset, batch_size=batch_size, shuffle=True,
                                             generator=torch.Generator().manual_seed(0))
        policy = make_policy(config, ds_meta=meta).train()
        preprocess, _ = make_pre_post_processors(config, dataset_stats=meta.stats)
        return policy, preprocess(next(iter(loader)))

    def step_ms(policy, batch, optimizer, bf16: bool = False) -> float:
        """Median ms of a training step, fp32 or with bf16 autocast of the whole forward."""

        def step():
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                loss, _ = policy.forward(batch)
            loss.backward()
            optimizer.step()
            optimizer.zero_grad()
        step()
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            step()
            times.append(time.perf_counter() - start)
        return 1e3 * sorted(times)[len(times) // 2]

    def bf16_rgb_encoders(policy) -> list:
        """bf16 autocast inside every RgbEncoder's forward (fp32 output), by module hooks; returns their handles."""
        scope = torch.autocast("cpu", dtype=torch.bfloat16)

        def enter(_module, _inputs) -> None:
            scope.__enter__()

        def leave(_module, _inputs, output):
            scope.__exit__(None, None, None)
            return output.float()

        encoders = [m for m in policy.modules() if isinstance(m, RgbEncoder)]
        return [h for m in encoders for h in (m.register_forward_pre_hook(enter), m.register_forward_hook(leave))]

    torch.manual_seed(0)
    rows = []
    for label, root, experts in (
        ("1 tactile expert", roots["tactile"], {"modalities": ["tactile"]}),
        ("3 experts", roots["camera+cloud+tactile"], {"modalities": ["rgb", "pointcloud", "tactile"]}),
        (f"1 point-cloud expert, all {DENSE_POINTS} points", roots["dense cloud"], {"modalities": ["pointcloud"]}),
        (f"1 DP3 point-cloud expert, {DENSE_POINTS} -> 512 points", roots["dense cloud"],
         {"experts": [ExpertSpec(**DP3_EXPERT)]}),
    ):
        policy, batch = policy_and_batch(root, experts)
        optimizer = torch.optim.AdamW(policy.get_optim_params(), lr=1e-4)
        with FlopCounterMode(display=False) as counter:
            loss, _ = policy.forward(batch)
            loss.backward()
        optimizer.zero_grad()
        row = {"policy": label, "gflop_per_step": counter.get_total_flops() / 1e9,
               "fp32_loop_ms": step_ms(policy, batch, optimizer),
               "bf16_loop_ms": step_ms(policy, batch, optimizer, bf16=True)}
        policy.model.batch_experts = True  # the batched (differentiable) ensemble
        row["fp32_batched_ms"] = step_ms(policy, batch, optimizer)
        policy.model.batch_experts = False
        handles = bf16_rgb_encoders(policy)
        row["bf16_rgb_encoder_only_ms"] = step_ms(policy, batch, optimizer)
        for handle in handles:
            handle.remove()
        policy.to(memory_format=torch.channels_last)  # the RGB encoder's 2-D convolutions in NHWC
        row["fp32_channels_last_ms"] = step_ms(policy, batch, optimizer)
        rows.append(row)
    return rows


def matmul_gflops(repeats: int = 20) -> float:
    """fp32 GFLOP/s of a 1024x1024 matmul with this process's threads (the CPU's practical peak)."""
    import torch

    a, b = torch.randn(1024, 1024), torch.randn(1024, 1024)
    a @ b
    start = time.perf_counter()
    for _ in range(repeats):
        a @ b
    return 2 * 1024**3 * repeats / (time.perf_counter() - start) / 1e9


def sections(runs: list[dict], updates: list[dict], prov: dict, settings: dict) -> list[dict]:
    """The lerobot-train runs and the in-process update steps (with their FLOP floors) as two sections."""
    for r in runs:
        r["data_share"] = r["data_ms"] / r["ms_per_step"]
    for r in updates:
        r["floor_ms"] = 1e3 * r["gflop_per_step"] / settings["matmul_gflops"]
    runs_section = schema.section(
        "runs", "lerobot-train, side by side", RUN_COLUMNS, runs, provenance=prov, settings=settings,
        description=f"Batch {settings['batch_size']}, U-Net {UNET}, {settings['steps']} steps per run (first "
        f"{settings['log_freq']} skipped), LiftTray demos (tactile: the main job's dataset; camera+cloud+tactile: one "
        f"96x128 camera, 128 points, tactile; dense cloud: {DENSE_POINTS} points, which the DP3 expert crops to the "
        "demos' box and farthest-point samples to 512, xyz only, inside the policy). `data` and `update` are "
        "lerobot-train's own `data_s` / `updt_s`; `ms/step` is the wall time per step between its log lines.")
    updates_section = schema.section(
        "updates", "Update step alone, in process", UPDATE_COLUMNS, updates, provenance=prov, settings=settings,
        description=f"Forward + backward + AdamW, batch {settings['batch_size']}, real batch, median of "
        f"{settings['repeats']}; floor = FLOPs / {settings['matmul_gflops']:.0f} GFLOP/s (fp32 1024^2 matmul here).")
    return [runs_section, updates_section]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workdir", type=Path, default=Path("runs/training_speed"))
    parser.add_argument("--tactile-episodes", type=int, default=100, help="demos in the tactile dataset")
    parser.add_argument("--camera-episodes", type=int, default=50,
                        help="demos in the 3-modality and the dense-cloud datasets")
    parser.add_argument("--steps", type=int, default=60, help="training steps per lerobot-train run")
    parser.add_argument("--log-freq", type=int, default=15, help="lerobot-train logging window (steps)")
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--repeats", type=int, default=5, help="timed update steps per in-process variant")
    parser.add_argument("--only", default="", help="regex: run only the lerobot-train runs whose name matches")
    args, run = schema.start(parser, SUITE, argv)
    work = args.workdir.resolve()
    roots = {}
    for name, flags in DATASETS.items():
        roots[name] = work / "data" / re.sub(r"[^a-z0-9]+", "_", name)
        episodes = args.tactile_episodes if name == "tactile" else args.camera_episodes
        print(f"dataset {name}: {roots[name]}", flush=True)
        record_dataset(roots[name], flags, episodes)
    runs = []
    for name, (dataset, loader, workers, flags) in RUNS.items():
        if args.only and not re.search(args.only, name):
            continue
        if "--policy.use_amp=true" in flags and not native_cpu_bf16():
            print(f"skipped {name}: this CPU has no native bf16 (HemiDiff refuses --policy.use_amp there)", flush=True)
            continue
        runs.append(train_run(name, roots[dataset], loader, workers, flags, args, work))
        print(json.dumps(runs[-1]), flush=True)
    import torch

    torch.set_num_threads(os.cpu_count() or 1)
    settings = {"batch_size": args.batch_size, "steps": args.steps, "log_freq": args.log_freq,
                "repeats": args.repeats, "matmul_gflops": matmul_gflops()}
    updates = update_costs(roots, args.batch_size, args.repeats)
    schema.merge(args.results, SUITE, TITLE, *sections(runs, updates, run.finish(), settings))


if __name__ == "__main__":
    main()
