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

BIN = Path(sys.executable).parent


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="hemidiff-quickstart", description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="LiftTray-v0", help="gym_bimanual task id (without the namespace)")
    parser.add_argument("--difficulty", default="easy", help="task difficulty preset")
    parser.add_argument("--episodes", type=int, default=50, help="successful scripted demonstrations to record")
    parser.add_argument("--modalities", nargs="+", default=["tactile"], help="sensor modalities recorded and used "
                        "by the experts besides the state (rgb, pointcloud, semantic, tactile)")
    parser.add_argument("--steps", type=int, default=3000, help="training steps")
    parser.add_argument("--batch-size", type=int, default=64, help="training batch size")
    parser.add_argument("--down-dims", default="[64,128,256]", help="U-Net channels per stage")
    parser.add_argument("--eval-episodes", type=int, default=10, help="evaluation episodes")
    parser.add_argument("--num-inference-steps", type=int, default=None, help="reverse steps (None = all 100)")
    parser.add_argument("--workdir", type=Path, default=Path("runs/quickstart"), help="where data, checkpoints and "
                        "evaluation results go")
    parser.add_argument("--seed", type=int, default=0, help="seed of demos and training")
    parser.add_argument("--force-eval", action="store_true", help="re-run the evaluation even if results exist")
    return parser.parse_args(argv)


def run(stage: str, cmd: list[str]) -> None:
    """Run one stage, streaming its progress display; stop with its exit code on failure."""
    print(f"\n=== {stage}\n$ {' '.join(map(str, cmd))}", flush=True)
    start = time.monotonic()
    result = subprocess.run([str(c) for c in cmd], check=False)
    if result.returncode != 0:
        sys.exit(f"{stage} failed (exit code {result.returncode})")
    print(f"=== {stage} done in {time.monotonic() - start:.0f} s", flush=True)


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    workdir = args.workdir.resolve()
    data, train_dir, eval_dir = workdir / "data", workdir / "train", workdir / "eval"
    modalities = [m for m in args.modalities if m != "state"]

    run("1/3 scripted demonstrations", [
        BIN / "hemidiff-demos", "--task", args.task, "--episodes", args.episodes, "--root", data,
        "--difficulty", args.difficulty, "--seed", args.seed, "--modalities", *modalities,
    ])

    checkpoint = train_dir / "checkpoints" / "last" / "pretrained_model"
    done = train_dir / "checkpoints" / f"{args.steps:06d}" / "pretrained_model" / "model.safetensors"
    if done.exists():
        print(f"\n=== 2/3 training: already done ({checkpoint})")
    else:
        resume = (train_dir / "checkpoints" / "last" / "pretrained_model" / "train_config.json").exists()
        cmd = [BIN / "lerobot-train"]
        if resume:
            cmd += [f"--config_path={checkpoint / 'train_config.json'}", "--resume=true"]
        else:
            cmd += [
                "--policy.type=hemidiff", f"--dataset.repo_id=local/{args.task.lower()}", f"--dataset.root={data}",
                "--policy.push_to_hub=false", "--policy.device=cpu", f"--policy.down_dims={args.down_dims}",
                f"--policy.modalities=[{','.join(modalities or ['state'])}]",
                f"--steps={args.steps}", f"--batch_size={args.batch_size}", f"--save_freq={args.steps}",
                "--log_freq=100", "--num_workers=1", f"--seed={args.seed}", f"--output_dir={train_dir}",
                "--wandb.enable=false",
            ]
        run("2/3 training HemiDiff (lerobot-train)", cmd)

    info_file = eval_dir / "eval_info.json"
    if args.force_eval or not info_file.exists():
        cmd = [
            BIN / "lerobot-eval", f"--policy.path={checkpoint}", "--env.type=bimanual", f"--env.task={args.task}",
            f"--env.difficulty={args.difficulty}", f"--env.modalities=[{','.join(modalities)}]",
            f"--eval.n_episodes={args.eval_episodes}", "--eval.batch_size=1", f"--output_dir={eval_dir}",
            "--policy.device=cpu", f"--seed={args.seed + 10_000}",
        ]
        if args.num_inference_steps:
            cmd.append(f"--policy.num_inference_steps={args.num_inference_steps}")
        if eval_dir.exists():
            shutil.rmtree(eval_dir)
        run("3/3 evaluation (lerobot-eval)", cmd)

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
