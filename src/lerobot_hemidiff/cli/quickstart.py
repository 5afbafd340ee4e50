"""`hemidiff-quickstart`: the project's main job, end to end on a CPU.

1. scripted demonstrations of a gym_bimanual task -> a local LeRobotDataset (`hemidiff-demos`);
2. train a small HemiDiff on them with LeRobot's own `lerobot-train --policy.type=hemidiff`;
3. evaluate the checkpoint in simulation with `lerobot-eval --env.type=bimanual`, printing the success rate and where
   the checkpoint and the rollout videos are.

Every stage is resumable: demos append to the dataset and skip episodes already recorded, a finished training run is
not repeated, and the evaluation is rerun only when asked (`--force-eval`). Defaults were chosen by measurement (see
`benchmarks/results/quickstart.md`).
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

from gym_bimanual.constants import WORKSPACE_BOX

from lerobot_hemidiff.configuration_hemidiff import NOISE_SCHEDULERS, PREDICTION_TYPES

BIN = Path(sys.executable).parent
MAIN_JOB_DIFFICULTY = '{"xy_range": [0.01, 0.01], "yaw_range_deg": 2.0}'
"""The default difficulty of LiftTray-v0 here: easy with the tray's pose randomised by +-1 cm and +-2 degrees instead
of +-3-4 cm and +-5 degrees: what the main job learns on a 2-core CPU (benchmarks/results/quickstart.md)."""
TABLE_FREE_BOX = (*WORKSPACE_BOX[0][:2], 0.008, *WORKSPACE_BOX[1])
"""Default crop box of the main job: the environment's workspace box without the table top."""


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="hemidiff-quickstart", description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="LiftTray-v0", help="gym_bimanual task id (without the namespace)")
    parser.add_argument("--difficulty", default=None, help="task difficulty: a preset (easy, medium, hard) or a JSON "
                        "dict of the task's difficulty fields, the rest from easy (default: LiftTray's "
                        "MAIN_JOB_DIFFICULTY, easy for the other tasks)")
    parser.add_argument("--episodes", type=int, default=100, help="successful scripted demonstrations to record")
    parser.add_argument("--modalities", nargs="+", default=["tactile"], help="sensor modalities "
                        "recorded and used by the experts besides the state (rgb, pointcloud, semantic, tactile)")
    parser.add_argument("--num-points", type=int, default=128, help="points per point cloud")
    parser.add_argument("--workspace-box", nargs=6, type=float, default=list(TABLE_FREE_BOX),
                        metavar=("X0", "Y0", "Z0", "X1", "Y1", "Z1"), help="point-cloud crop box (m); the default "
                        "starts 8 mm above the table top, so the points land on the objects and arms (DP3's crop)")
    parser.add_argument("--steps", type=int, default=3000, help="training steps")
    parser.add_argument("--batch-size", type=int, default=64, help="training batch size")
    parser.add_argument("--down-dims", default="[64,128,256]", help="U-Net channels per stage")
    parser.add_argument("--prediction-type", choices=PREDICTION_TYPES, default="sample", help="what the experts' "
                        "U-Nets predict: the noise (epsilon, the policy's default) or the clean action chunk (sample)")
    parser.add_argument("--save-freq", type=int, default=None, help="checkpoint every N steps (default: at the end)")
    parser.add_argument("--num-workers", type=int, default=0, help="data-loader processes; 0 reads in the training "
                        "process, which the fast dataset reader makes cheap, and leaves every core to the update")
    parser.add_argument("--eval-episodes", type=int, default=20, help="evaluation episodes")
    parser.add_argument("--noise-scheduler", choices=NOISE_SCHEDULERS, default="DDIM", help="sampler stored in the "
                        "checkpoint and used by the evaluation")
    parser.add_argument("--inference-steps", type=int, default=10, help="reverse steps (network evaluations) per "
                        "chunk, stored in the checkpoint and used by the evaluation")
    parser.add_argument("--workdir", type=Path, default=Path("runs/quickstart"), help="where data, checkpoints and "
                        "evaluation results go")
    parser.add_argument("--seed", type=int, default=0, help="seed of demos and training")
    parser.add_argument("--force-eval", action="store_true", help="re-run the evaluation even if results exist")
    args = parser.parse_args(argv)
    if args.difficulty is None:
        args.difficulty = MAIN_JOB_DIFFICULTY if args.task.removeprefix("gym_bimanual/") == "LiftTray-v0" else "easy"
    return args


def run(stage: str, cmd: list[str]) -> None:
    """Run one stage, streaming its progress display; stop with its exit code on failure."""
    print(f"\n=== {stage}\n$ {' '.join(map(str, cmd))}", flush=True)
    start = time.monotonic()
    result = subprocess.run([str(c) for c in cmd], check=False)
    if result.returncode != 0:
        sys.exit(f"{stage} failed (exit code {result.returncode})")
    print(f"=== {stage} done in {time.monotonic() - start:.0f} s", flush=True)


def sensor_modalities(args: argparse.Namespace) -> list[str]:
    """The recorded sensor modalities (``--modalities`` without ``state``, which is always there)."""
    return [m for m in args.modalities if m != "state"]


def demo_command(args: argparse.Namespace, data: Path, modalities: list[str]) -> list:
    """The `hemidiff-demos` call of stage 1."""
    return [
        BIN / "hemidiff-demos", "--task", args.task, "--episodes", args.episodes, "--root", data,
        "--difficulty", args.difficulty, "--seed", args.seed, "--num-points", args.num_points,
        "--workspace-box", *args.workspace_box, "--modalities", *modalities,
    ]


def train_command(args: argparse.Namespace, data: Path, train_dir: Path, modalities: list[str]) -> list:
    """The `lerobot-train` call of stage 2 (a resume when an unfinished run is there)."""
    checkpoint = train_dir / "checkpoints" / "last" / "pretrained_model"
    if (checkpoint / "train_config.json").exists():
        return [BIN / "lerobot-train", f"--config_path={checkpoint / 'train_config.json'}", "--resume=true"]
    return [
        BIN / "lerobot-train", "--policy.type=hemidiff", f"--dataset.repo_id=local/{args.task.lower()}",
        f"--dataset.root={data}", "--policy.push_to_hub=false", "--policy.device=cpu",
        f"--policy.down_dims={args.down_dims}", f"--policy.modalities=[{','.join(modalities or ['state'])}]",
        f"--steps={args.steps}", f"--batch_size={args.batch_size}", f"--save_freq={args.save_freq or args.steps}",
        "--log_freq=100", f"--num_workers={args.num_workers}", f"--seed={args.seed}", f"--output_dir={train_dir}",
        "--wandb.enable=false", f"--policy.prediction_type={args.prediction_type}", *sampler_flags(args),
    ]


def eval_command(args: argparse.Namespace, checkpoint: Path, eval_dir: Path, modalities: list[str]) -> list:
    """The `lerobot-eval` call of stage 3, with the demonstrations' sensor settings."""
    box = args.workspace_box
    cmd = [
        BIN / "lerobot-eval", f"--policy.path={checkpoint}", "--env.type=bimanual", f"--env.task={args.task}",
        f"--env.difficulty={args.difficulty}", f"--env.modalities=[{','.join(modalities)}]",
        f"--env.num_points={args.num_points}",
        f"--env.workspace_box=[[{box[0]},{box[1]},{box[2]}],[{box[3]},{box[4]},{box[5]}]]",
        f"--eval.n_episodes={args.eval_episodes}", "--eval.batch_size=1",
        f"--output_dir={eval_dir}", "--policy.device=cpu", f"--seed={args.seed + 10_000}",
    ]
    return [*cmd, *sampler_flags(args)]


def sampler_flags(args: argparse.Namespace) -> list[str]:
    """The sampler's `--policy.*` flags, the same for training (stored in the checkpoint) and evaluation."""
    return [f"--policy.noise_scheduler_type={args.noise_scheduler}", f"--policy.num_inference_steps={args.inference_steps}"]


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    workdir = args.workdir.resolve()
    data, train_dir, eval_dir = workdir / "data", workdir / "train", workdir / "eval"
    modalities = sensor_modalities(args)

    run("1/3 scripted demonstrations", demo_command(args, data, modalities))

    checkpoint = train_dir / "checkpoints" / "last" / "pretrained_model"
    done = train_dir / "checkpoints" / f"{args.steps:06d}" / "pretrained_model" / "model.safetensors"
    if done.exists():
        print(f"\n=== 2/3 training: already done ({checkpoint})")
    else:
        run("2/3 training HemiDiff (lerobot-train)", train_command(args, data, train_dir, modalities))

    info_file = eval_dir / "eval_info.json"
    if args.force_eval or not info_file.exists():
        if eval_dir.exists():
            shutil.rmtree(eval_dir)
        run("3/3 evaluation (lerobot-eval)", eval_command(args, checkpoint, eval_dir, modalities))

    info = json.loads(info_file.read_text())
    overall = info.get("overall", info.get("aggregated", {}))
    success = overall.get("pc_success")
    videos = sorted((eval_dir / "videos").rglob("*.mp4")) if (eval_dir / "videos").exists() else []
    print("\n" + "=" * 60)
    print(f"task {args.task} ({args.difficulty}), {args.eval_episodes} evaluation episodes")
    print(f"success rate: {success:.1f}%" if success is not None else f"evaluation summary: {overall}")
    print(f"checkpoint:   {checkpoint}")
    print(f"rollout video: {videos[0] if videos else '(none written)'}")
    print(f"results:      {info_file}")


if __name__ == "__main__":
    main()
