"""`hemidiff-quickstart`: the project's main job, end to end on a CPU.

1. scripted demonstrations of a gym_bimanual task -> a local LeRobotDataset (`hemidiff-demos`);
2. train a HemiDiff on them with LeRobot's own `lerobot-train --config_path=configs/main_job/train.json`;
3. evaluate the checkpoint in simulation with `lerobot-eval --config_path=configs/main_job/eval.json`, printing the
   success rate and where the checkpoint and the rollout videos are;
4. run one more episode from the evaluation's first seed, printing each arm's mean router weight per expert and
   writing the weights per chunk (router_weights.json, and router_weights.png with matplotlib) next to the videos.

The run's settings are the two config files (`--config-dir`); each option below overrides one field of them for
every stage (the demos are recorded with the evaluation env's settings and the policy's modalities). Every
stage is resumable: demos append to the dataset and skip episodes already recorded, a finished training run is not
repeated, and the evaluation is rerun only when asked (`--force-eval`).
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

from lerobot_hemidiff.configuration_hemidiff import NOISE_SCHEDULERS, PREDICTION_TYPES

BIN = Path(sys.executable).parent
CONFIG_DIR = Path(__file__).resolve().parents[3] / "configs" / "main_job"
"""The repository's `configs/main_job/` (train.json, eval.json)."""
EVAL_SEED_OFFSET = 10_000
"""With `--seed S` the evaluation runs from seed S + EVAL_SEED_OFFSET, away from the demos' seeds S, S+1, ..."""


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="hemidiff-quickstart", description=__doc__.splitlines()[0])
    parser.add_argument("--config-dir", type=Path, default=CONFIG_DIR, help="folder with train.json (lerobot-train) "
                        "and eval.json (lerobot-eval) (default: the repository's configs/main_job)")
    parser.add_argument("--task", help="gym_bimanual task id (without the namespace)")
    parser.add_argument("--difficulty", help="task difficulty: a preset (easy, medium, hard) or a JSON dict of the "
                        "task's difficulty fields, the rest from easy")
    parser.add_argument("--episodes", type=int, default=30, help="successful scripted demonstrations to record")
    parser.add_argument("--modalities", nargs="+", help="sensor modalities recorded and used by the experts besides "
                        "the state (rgb, pointcloud, semantic, tactile; `state` alone: a state expert)")
    parser.add_argument("--num-points", type=int, help="points per point cloud")
    parser.add_argument("--workspace-box", nargs=6, type=float, metavar=("X0", "Y0", "Z0", "X1", "Y1", "Z1"),
                        help="point-cloud crop box (m)")
    parser.add_argument("--steps", type=int, help="training steps")
    parser.add_argument("--batch-size", type=int, help="training batch size")
    parser.add_argument("--down-dims", help="U-Net channels per stage, e.g. [64,128,256]")
    parser.add_argument("--prediction-type", choices=PREDICTION_TYPES, help="what the experts' U-Nets predict: the "
                        "noise (epsilon) or the clean action chunk (sample)")
    parser.add_argument("--save-freq", type=int, help="checkpoint every N steps (default: at the end)")
    parser.add_argument("--num-workers", type=int, help="data-loader processes (0: read in the training process)")
    parser.add_argument("--eval-episodes", type=int, help="evaluation episodes")
    parser.add_argument("--noise-scheduler", choices=NOISE_SCHEDULERS, help="sampler stored in the checkpoint")
    parser.add_argument("--inference-steps", type=int, help="reverse steps (network evaluations) per chunk, stored "
                        "in the checkpoint")
    parser.add_argument("--workdir", type=Path, default=Path("runs/quickstart"), help="where data, checkpoints and "
                        "evaluation results go")
    parser.add_argument("--seed", type=int, help="seed of demos and training (evaluation: seed + 10000)")
    parser.add_argument("--force-eval", action="store_true", help="re-run the evaluation even if results exist")
    args = parser.parse_args(argv)
    for name in ("train.json", "eval.json"):
        if not (args.config_dir / name).exists():
            parser.error(f"--config-dir {args.config_dir} has no {name} (the repository's configs/main_job has both)")
    return args


class MainJob:
    """The main job's settings: the config files with the command line's overrides applied
    (`MainJob(parse_args([]))`: the defaults)."""

    def __init__(self, args: argparse.Namespace):
        self.args, self.workdir = args, args.workdir
        self.train = json.loads((args.config_dir / "train.json").read_text())
        self.eval = json.loads((args.config_dir / "eval.json").read_text())
        env, policy = self.eval["env"], self.train["policy"]
        self.task = args.task or env["task"]
        # the config's difficulty is its task's; another task starts from its easy preset
        self.difficulty = args.difficulty or (_json(env.get("difficulty", "easy")) if self.task == env["task"] else "easy")
        self.policy_modalities = ["state"] if args.modalities == ["state"] else args.modalities or policy["modalities"]
        self.modalities = [m for m in self.policy_modalities if m != "state"]
        self.num_points = args.num_points or env.get("num_points")
        self.cameras, self.image_size = env.get("cameras"), env.get("image_size")
        self.workspace_box = (
            [args.workspace_box[:3], args.workspace_box[3:]] if args.workspace_box else env.get("workspace_box")
        )
        self.seed = self.train.get("seed", 0) if args.seed is None else args.seed
        self.eval_seed = self.eval.get("seed", _lerobot_eval_seed()) if args.seed is None else args.seed + EVAL_SEED_OFFSET
        self.steps = args.steps or self.train["steps"]

    def crop_flags(self) -> list:
        """`hemidiff-demos`'s point-cloud crop option, when the config or the command line sets one."""
        return ["--workspace-box", *self.workspace_box[0], *self.workspace_box[1]] if self.workspace_box else []

    def sampler_overrides(self) -> dict:
        """Sampler fields of the policy config given on the command line (stored in the checkpoint by training;
        applied again at evaluation and in the router trace)."""
        fields = {"noise_scheduler_type": self.args.noise_scheduler, "num_inference_steps": self.args.inference_steps}
        return {k: v for k, v in fields.items() if v is not None}

    def sampler_flags(self) -> list[str]:
        """`--policy.*` flags of `sampler_overrides`."""
        return [f"--policy.{k}={v}" for k, v in self.sampler_overrides().items()]

    def env_config(self):
        """The evaluation env as lerobot-eval builds it from eval.json and the overrides (for the router trace)."""
        from lerobot_hemidiff.env_config import BimanualEnvConfig

        fields = {k: v for k, v in self.eval["env"].items() if k != "type"}
        fields.update(task=self.task, difficulty=json.loads(self.difficulty) if self.difficulty.startswith("{")
                      else self.difficulty, modalities=self.modalities)
        if self.num_points:
            fields["num_points"] = self.num_points
        if self.workspace_box:
            fields["workspace_box"] = self.workspace_box
        return BimanualEnvConfig(**fields)


def _lerobot_eval_seed() -> int:
    """lerobot-eval's `--seed` when its config gives none."""
    from dataclasses import fields

    from lerobot.configs.eval import EvalPipelineConfig

    return next(f.default for f in fields(EvalPipelineConfig) if f.name == "seed")


def _json(value) -> str:
    return value if isinstance(value, str) else json.dumps(value, separators=(",", ":"))


def run(stage: str, cmd: list[str]) -> None:
    """Run one stage, streaming its progress display; stop with its exit code on failure."""
    print(f"\n=== {stage}\n$ {' '.join(map(str, cmd))}", flush=True)
    start = time.monotonic()
    result = subprocess.run([str(c) for c in cmd], check=False)
    if result.returncode != 0:
        sys.exit(f"{stage} failed (exit code {result.returncode})")
    print(f"=== {stage} done in {time.monotonic() - start:.0f} s", flush=True)


def demo_command(job: MainJob, data: Path) -> list:
    """The `hemidiff-demos` call of stage 1: the evaluation env's settings, the policy's modalities."""
    cmd = [
        BIN / "hemidiff-demos", "--task", job.task, "--episodes", job.args.episodes, "--root", data,
        "--difficulty", job.difficulty, "--seed", job.seed,
    ]
    if job.num_points:
        cmd += ["--num-points", job.num_points]
    if job.cameras:
        cmd += ["--cameras", *job.cameras]
    if job.image_size:
        cmd += ["--image-size", *job.image_size]
    return [*cmd, *job.crop_flags(), "--modalities", *job.modalities]


def train_command(job: MainJob, data: Path, train_dir: Path) -> list:
    """The `lerobot-train` call of stage 2 (a resume when an unfinished run is there)."""
    checkpoint = train_dir / "checkpoints" / "last" / "pretrained_model"
    if (checkpoint / "train_config.json").exists():
        return [BIN / "lerobot-train", f"--config_path={checkpoint / 'train_config.json'}", "--resume=true"]
    a = job.args
    overrides = (("--steps", a.steps), ("--batch_size", a.batch_size), ("--num_workers", a.num_workers),
                 ("--seed", a.seed), ("--policy.down_dims", a.down_dims), ("--policy.prediction_type", a.prediction_type))
    return [
        BIN / "lerobot-train", f"--config_path={job.args.config_dir / 'train.json'}",
        f"--dataset.repo_id=local/{job.task.lower()}", f"--dataset.root={data}", f"--output_dir={train_dir}",
        f"--policy.modalities={json.dumps(job.policy_modalities)}", f"--save_freq={a.save_freq or job.steps}",
        *(f"{flag}={value}" for flag, value in overrides if value is not None), *job.sampler_flags(),
    ]


def eval_command(job: MainJob, checkpoint: Path, eval_dir: Path) -> list:
    """The `lerobot-eval` call of stage 3, with the demonstrations' sensor settings."""
    a = job.args
    cmd = [
        BIN / "lerobot-eval", f"--config_path={job.args.config_dir / 'eval.json'}", f"--policy.path={checkpoint}",
        "--policy.device=cpu", f"--env.task={job.task}", f"--env.difficulty={job.difficulty}",
        f"--env.modalities=[{','.join(job.modalities)}]", f"--output_dir={eval_dir}",
    ]
    if a.num_points:
        cmd.append(f"--env.num_points={a.num_points}")
    if a.workspace_box:
        cmd.append(f"--env.workspace_box={json.dumps(job.workspace_box)}")
    if a.eval_episodes:
        cmd.append(f"--eval.n_episodes={a.eval_episodes}")
    if a.seed is not None:
        cmd.append(f"--seed={job.eval_seed}")
    return [*cmd, *job.sampler_flags()]


def router_weights(job: MainJob, checkpoint: Path, out: Path) -> None:
    """Stage 4: one episode from the evaluation's first seed; prints the mean router weights per arm and writes them
    per chunk to `out`/router_weights.json (and .png when matplotlib is installed)."""
    from lerobot_hemidiff import router_trace

    print(f"\n=== 4/4 router weights over one episode (seed {job.eval_seed})", flush=True)
    episode = router_trace.trace(job.env_config(), checkpoint, job.eval_seed, **job.sampler_overrides())
    out.mkdir(parents=True, exist_ok=True)
    (out / "router_weights.json").write_text(json.dumps(episode, indent=1))
    print(router_trace.describe(episode))
    try:
        router_trace.plot({"nominal": episode}, out / "router_weights.png", title=f"{job.task} ({job.difficulty})")
        print(f"router plot:  {out / 'router_weights.png'}")
    except ImportError:
        print(f"router plot:  not drawn (matplotlib is not installed: pip install 'lerobot_policy_hemidiff[bench]'); "
              f"weights per chunk in {out / 'router_weights.json'}")


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    job = MainJob(args)
    workdir = args.workdir.resolve()
    data, train_dir, eval_dir = workdir / "data", workdir / "train", workdir / "eval"

    run("1/4 scripted demonstrations", demo_command(job, data))

    checkpoint = train_dir / "checkpoints" / "last" / "pretrained_model"
    done = train_dir / "checkpoints" / f"{job.steps:06d}" / "pretrained_model" / "model.safetensors"
    if done.exists():
        print(f"\n=== 2/4 training: already done ({checkpoint})")
    else:
        run("2/4 training HemiDiff (lerobot-train)", train_command(job, data, train_dir))

    info_file = eval_dir / "eval_info.json"
    if args.force_eval or not info_file.exists():
        if eval_dir.exists():
            shutil.rmtree(eval_dir)
        run("3/4 evaluation (lerobot-eval)", eval_command(job, checkpoint, eval_dir))

    videos = sorted((eval_dir / "videos").rglob("*.mp4")) if (eval_dir / "videos").exists() else []
    router_weights(job, checkpoint, videos[0].parent if videos else eval_dir)

    info = json.loads(info_file.read_text())
    overall = info.get("overall", info.get("aggregated", {}))
    success = overall.get("pc_success")
    print("\n" + "=" * 60)
    print(f"task {job.task} ({job.difficulty}), {overall.get('n_episodes', '?')} evaluation episodes")
    print(f"success rate: {success:.1f}%" if success is not None else f"evaluation summary: {overall}")
    print(f"checkpoint:   {checkpoint}")
    print(f"rollout video: {videos[0] if videos else '(none written)'}")
    print(f"results:      {info_file}")


if __name__ == "__main__":
    main()
