"""Training speed, side by side in one run: samples/s and ms per step split into data and compute, with each step's
FLOP floor, for LeRobot's `diffusion` and HemiDiff (1 tactile expert; 3 experts: camera, point cloud, tactile).

Run from the repository root (about 20 minutes on the project's 2-core CPU):

    MUJOCO_GL=egl .venv/bin/python benchmarks/training_speed.py --workdir runs/training_speed

1. Records two LiftTray datasets with `hemidiff-demos` (kept in the workdir and reused): the main job's (state +
   16x16x4 tactile, `--tactile-episodes`) and a 3-modality one (one 96x128 `top` camera, 128-point cloud, tactile).
2. Runs `lerobot-train` for `--steps` steps per configuration (one after another, nothing else running) and reads
   its own `data_s` / `updt_s` meters and loss, skipping the first logging window (start-up); `ms/step` is the wall
   time between the log lines, so it includes everything the loop does. The loader is LeRobot's (`stock`,
   `HEMIDIFF_FAST_DATASET=0`) or this project's (`fast`).
3. Measures the update alone in this process at batch 64 (fp32 vs bf16 autocast; looped vs batched experts) and
   counts its FLOPs (`torch.utils.flop_counter`, forward + backward); the floor is FLOPs / the fp32 matmul rate this
   CPU reaches with the same threads.

Writes `benchmarks/results/training_speed.json` and `.md` with the git commit and the load average.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("WANDB_MODE", "disabled")

from provenance import MACHINE, git_commit, write_results

from lerobot_hemidiff.cli.quickstart import MAIN_JOB_DIFFICULTY, TABLE_FREE_BOX

RESULTS = Path(__file__).parent / "results"
BIN = Path(sys.executable).parent
UNET = "[64,128,256]"
DATASETS = {
    "tactile": ["--modalities", "tactile", "--num-points", "128"],
    "camera+cloud+tactile": ["--modalities", "rgb", "pointcloud", "tactile", "--cameras", "top", "--image-size",
                             "96", "128", "--num-points", "128"],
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
}
LOG_LINE = re.compile(r"step:(\S+) .*?loss:([\d.]+) .*?updt_s:([\d.]+) data_s:([\d.]+)")


def record_dataset(root: Path, flags: list[str], episodes: int) -> None:
    subprocess.run(
        [str(BIN / "hemidiff-demos"), "--task", "LiftTray-v0", "--episodes", str(episodes), "--root", str(root),
         "--difficulty", MAIN_JOB_DIFFICULTY, "--seed", "0", "--workspace-box", *map(str, TABLE_FREE_BOX), *flags],
        check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )


def train_run(name: str, root: Path, loader: str, workers: int, flags: list[str], args, work: Path) -> dict:
    """One lerobot-train run; the meters of every logging window after the first, averaged."""
    out = work / "train" / re.sub(r"[^a-z0-9]+", "_", name.lower())
    cmd = [
        str(BIN / "lerobot-train"), f"--dataset.repo_id=local/{root.name}", f"--dataset.root={root}",
        "--policy.push_to_hub=false", "--policy.device=cpu", f"--steps={args.steps}",
        f"--batch_size={args.batch_size}", f"--log_freq={args.log_freq}", f"--save_freq={10 * args.steps}",
        "--save_checkpoint=false", f"--num_workers={workers}", "--seed=0", f"--output_dir={out}",
        "--wandb.enable=false", *flags,
    ]
    env = os.environ | {"HEMIDIFF_FAST_DATASET": "1" if loader == "fast" else "0"}
    windows, start = [], time.monotonic()
    with subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True) as proc:
        tail = []
        for line in proc.stdout:
            tail = [*tail[-30:], line]
            if match := LOG_LINE.search(line):
                windows.append((time.monotonic(), *map(float, match.groups()[1:])))
    if proc.returncode != 0 or len(windows) < 2:
        raise RuntimeError(f"{name}: lerobot-train failed (exit {proc.returncode}):\n{''.join(tail)}")
    later = windows[1:]
    ms_step = 1e3 * (later[-1][0] - windows[0][0]) / (args.log_freq * len(later))
    return {
        "name": name, "dataset": root.name, "loader": loader, "num_workers": workers, "flags": flags,
        "ms_per_step": ms_step, "samples_per_s": args.batch_size / ms_step * 1e3,
        "data_ms": 1e3 * sum(w[3] for w in later) / len(later),
        "update_ms": 1e3 * sum(w[2] for w in later) / len(later),
        "loss_last_window": later[-1][1], "wall_s": time.monotonic() - start,
    }


def update_costs(roots: dict[str, Path], batch_size: int, repeats: int) -> list[dict]:
    """ms per update step (forward + backward + AdamW) at `batch_size` on real batches, and its FLOPs."""
    import torch
    from lerobot.configs.types import FeatureType
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.policies.factory import make_policy, make_pre_post_processors
    from lerobot.utils.feature_utils import dataset_to_policy_features
    from torch.utils.flop_counter import FlopCounterMode

    from lerobot_hemidiff import HemiDiffConfig
    from lerobot_hemidiff.encoders.rgb import RgbEncoder

    def policy_and_batch(root: Path, modalities: list[str]):
        meta = LeRobotDataset("local/x", root=root).meta
        features = dataset_to_policy_features(meta.features)
        config = HemiDiffConfig(device="cpu", modalities=modalities, down_dims=(64, 128, 256), push_to_hub=False)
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

    def step_ms(policy, batch, optimizer, dtype=None) -> float:
        """Median ms of a training step: fp32, bf16 autocast of the whole forward, or of the RGB encoders only."""
        rgb = [m for m in policy.modules() if isinstance(m, RgbEncoder)]
        plain = [m.forward for m in rgb]
        if dtype == "bf16 rgb":
            for module, forward in zip(rgb, plain, strict=True):
                module.forward = lambda images, f=forward: autocast_bf16(f, images).float()

        def step():
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=dtype == "bf16"):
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
        for module, forward in zip(rgb, plain, strict=True):
            module.forward = forward
        return 1e3 * sorted(times)[len(times) // 2]

    def autocast_bf16(forward, images):
        with torch.autocast("cpu", dtype=torch.bfloat16):
            return forward(images)

    torch.manual_seed(0)
    rows = []
    for label, root, modalities in (("1 tactile expert", roots["tactile"], ["tactile"]),
                                    ("3 experts", roots["camera+cloud+tactile"], ["rgb", "pointcloud", "tactile"])):
        policy, batch = policy_and_batch(root, modalities)
        optimizer = torch.optim.AdamW(policy.get_optim_params(), lr=1e-4)
        with FlopCounterMode(display=False) as counter:
            loss, _ = policy.forward(batch)
            loss.backward()
        optimizer.zero_grad()
        row = {"policy": label, "gflop_per_step": counter.get_total_flops() / 1e9,
               "fp32_loop_ms": step_ms(policy, batch, optimizer),
               "bf16_loop_ms": step_ms(policy, batch, optimizer, "bf16")}
        looped = policy.model.expert_noise
        policy.model.expert_noise = policy.model.ensemble.noise  # the batched (differentiable) ensemble
        row["fp32_batched_ms"] = step_ms(policy, batch, optimizer)
        policy.model.expert_noise = looped
        row["bf16_rgb_encoder_only_ms"] = step_ms(policy, batch, optimizer, "bf16 rgb")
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


def markdown(result: dict) -> str:
    lines = [
        "# Training speed: LeRobot diffusion and HemiDiff, stock vs fast dataset reader", "",
        f"Command: `{result['command']}` at commit {result['git_commit']}; {result['machine']}; load average "
        f"{result['load_average_before'][0]:.1f} before, {result['load_average_after'][0]:.1f} after. Batch "
        f"{result['batch_size']}, U-Net {UNET}, {result['steps']} steps per run (first {result['log_freq']} skipped), "
        "LiftTray demos (tactile: the main job's dataset; camera+cloud+tactile: one 96x128 camera, 128 points, "
        "tactile). `data` and `update` are lerobot-train's own `data_s` / `updt_s`; `ms/step` is the wall time "
        "per step between its log lines.", "",
        "| run | dataset | loader | workers | ms/step | samples/s | data ms | update ms | data share | loss |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in result["runs"]:
        lines.append(
            f"| {r['name']} | {r['dataset']} | {r['loader']} | {r['num_workers']} | {r['ms_per_step']:.0f} | "
            f"{r['samples_per_s']:.0f} | {r['data_ms']:.0f} | {r['update_ms']:.0f} | "
            f"{r['data_ms'] / r['ms_per_step']:.0%} | {r['loss_last_window']:.3f} |"
        )
    lines += [
        "", f"Update step alone (forward + backward + AdamW, batch {result['batch_size']}, real batch, median of "
        f"{result['repeats']}); floor = FLOPs / {result['matmul_gflops']:.0f} GFLOP/s (fp32 1024^2 matmul here):", "",
        "| policy | GFLOP/step | floor ms | fp32 looped ms | fp32 batched experts ms | bf16 autocast ms | bf16 RGB "
        "encoder only ms | fp32 channels-last ms |", "|---|---|---|---|---|---|---|---|",
    ]
    for r in result["updates"]:
        lines.append(
            f"| {r['policy']} | {r['gflop_per_step']:.1f} | {1e3 * r['gflop_per_step'] / result['matmul_gflops']:.0f}"
            f" | {r['fp32_loop_ms']:.0f} | {r['fp32_batched_ms']:.0f} | {r['bf16_loop_ms']:.0f} | "
            f"{r['bf16_rgb_encoder_only_ms']:.0f} | {r['fp32_channels_last_ms']:.0f} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workdir", type=Path, default=Path("runs/training_speed"))
    parser.add_argument("--tactile-episodes", type=int, default=100, help="demos in the tactile dataset")
    parser.add_argument("--camera-episodes", type=int, default=50, help="demos in the 3-modality dataset")
    parser.add_argument("--steps", type=int, default=60, help="training steps per lerobot-train run")
    parser.add_argument("--log-freq", type=int, default=15, help="lerobot-train logging window (steps)")
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--repeats", type=int, default=5, help="timed update steps per in-process variant")
    parser.add_argument("--only", default="", help="regex: run only the lerobot-train runs whose name matches")
    parser.add_argument("--out", type=Path, default=RESULTS / "training_speed")
    args = parser.parse_args(argv)
    load_before, commit = os.getloadavg(), git_commit()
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
        runs.append(train_run(name, roots[dataset], loader, workers, flags, args, work))
        print(json.dumps(runs[-1]), flush=True)
    import torch

    torch.set_num_threads(os.cpu_count() or 1)
    result = {
        "command": "python benchmarks/training_speed.py " + " ".join(argv or sys.argv[1:]), "git_commit": commit,
        "machine": MACHINE, "load_average_before": load_before,
        "batch_size": args.batch_size, "steps": args.steps, "log_freq": args.log_freq, "repeats": args.repeats,
        "matmul_gflops": matmul_gflops(), "runs": runs, "updates": update_costs(roots, args.batch_size, args.repeats),
    }
    result |= {"load_average_after": os.getloadavg()}
    write_results(args.out, result, markdown)


if __name__ == "__main__":
    main()
