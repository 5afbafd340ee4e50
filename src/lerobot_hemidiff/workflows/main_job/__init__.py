"""The project's main job, end to end on a CPU (`hemidiff-quickstart`):

1. scripted demonstrations of a gym_bimanual task -> a local LeRobotDataset (`hemidiff-demos`);
2. train a HemiDiff on them with LeRobot's own `lerobot-train --config_path=<config dir>/train.json`;
3. evaluate the checkpoint in simulation with `lerobot-eval --config_path=<config dir>/eval.json`, printing the
   success rate and where the checkpoint and the rollout videos are;
4. evaluate it again on the same seeds with a corrupted camera (`perturbation`, default `CORRUPTED_CAMERA`: every
   light dimmed, which the depth behind the point cloud does not see), evaluation only;
5. run one more episode from the evaluation's first seed, nominal and corrupted, printing each arm's mean router
   weight per expert and writing the weights per chunk (router_weights.json, and router_weights.png with
   matplotlib) next to the videos.

The run's settings are two LeRobot config files, train.json and eval.json, in `MainJobOptions.config_dir`: by default
the ones packaged next to this module (`CONFIG_DIR`). Every other option overrides one field of them for every stage
(the demos are recorded with the evaluation env's settings and the policy's modalities). Every stage is resumable:
demos append to the dataset and skip episodes already recorded, a finished training run is not repeated, and the
evaluation is rerun only when asked (`force_eval`).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from lerobot_hemidiff.modalities import table_row

BIN = Path(sys.executable).parent
CONFIG_FILES = ("train.json", "eval.json")
"""The main job's config files: lerobot-train's and lerobot-eval's `--config_path`."""
CONFIG_DIR = Path(resources.files(__name__))
"""The packaged config files' folder (this package's own: train.json, eval.json)."""
EVAL_SEED_OFFSET = 10_000
"""With `seed` S the evaluation runs from seed S + EVAL_SEED_OFFSET, away from the demos' seeds S, S+1, ..."""
CORRUPTED_CAMERA = '{"lighting": {"brightness": [0.3, 0.6]}}'
"""The perturbed evaluation's default `--env.perturbations`: every light scaled by one factor in [0.3, 0.6] per
episode (the `cpu` protocol's lighting row)."""


@dataclass
class MainJobOptions:
    """Where the configs and the outputs are, and overrides of single config fields (None: the config's value)."""

    config_dir: Path = CONFIG_DIR
    workdir: Path = Path("runs/quickstart")
    task: str | None = None  # gym_bimanual task id without the namespace
    difficulty: str | None = None  # a preset or a JSON dict of difficulty fields
    episodes: int = 30  # successful scripted demonstrations
    modalities: list[str] | None = None  # sensor modalities of the experts; ["state"]: one state expert
    num_points: int | None = None
    workspace_box: list[float] | None = None  # X0 Y0 Z0 X1 Y1 Z1 (m)
    steps: int | None = None
    batch_size: int | None = None
    down_dims: str | None = None  # e.g. "[64,128,256]"
    prediction_type: str | None = None
    save_freq: int | None = None  # default: a checkpoint at the end only
    num_workers: int | None = None
    eval_episodes: int | None = None
    noise_scheduler: str | None = None
    inference_steps: int | None = None
    seed: int | None = None  # demos and training; the evaluation: seed + EVAL_SEED_OFFSET
    force_eval: bool = False
    perturbation: str | None = CORRUPTED_CAMERA  # JSON `--env.perturbations` of stage 4; None: no stage 4


def check_config_dir(config_dir: Path) -> None:
    """Raise ValueError naming the first of CONFIG_FILES that `config_dir` lacks."""
    for name in CONFIG_FILES:
        if not (Path(config_dir) / name).is_file():
            raise ValueError(f"--config-dir {config_dir} has no {name} (it needs {' and '.join(CONFIG_FILES)}, as "
                             f"the packaged {CONFIG_DIR} has)")


class MainJob:
    """The main job's settings: the config files with the options' overrides applied (`MainJob(MainJobOptions())`:
    the defaults), and its folders under the resolved workdir."""

    def __init__(self, options: MainJobOptions):
        check_config_dir(options.config_dir)
        self.options, self.workdir = options, Path(options.workdir)
        self.train = json.loads((Path(options.config_dir) / "train.json").read_text())
        self.eval = json.loads((Path(options.config_dir) / "eval.json").read_text())
        env, policy = self.eval["env"], self.train["policy"]
        self.task = options.task or env["task"]
        # the config's difficulty is its task's; another task starts from its easy preset
        self.difficulty = options.difficulty or (
            difficulty_text(env.get("difficulty", "easy")) if self.task == env["task"] else "easy")
        self.policy_modalities = (["state"] if options.modalities == ["state"]
                                  else options.modalities or policy["modalities"])
        self.modalities = [m for m in self.policy_modalities if table_row(m).reads_keys]
        self.num_points = options.num_points or env.get("num_points")
        self.cameras, self.image_size = env.get("cameras"), env.get("image_size")
        box = options.workspace_box
        self.workspace_box = [list(box[:3]), list(box[3:])] if box else env.get("workspace_box")
        self.seed = self.train.get("seed", 0) if options.seed is None else options.seed
        self.eval_seed = (self.eval.get("seed", _lerobot_eval_seed()) if options.seed is None
                          else options.seed + EVAL_SEED_OFFSET)
        self.steps = options.steps or self.train["steps"]
        root = self.workdir.resolve()
        self.data_dir, self.train_dir, self.eval_dir = root / "data", root / "train", root / "eval"
        self.perturbation = parse_perturbation(options.perturbation)
        self.perturbed_eval_dir = root / "eval_perturbed"
        self.checkpoint = last_checkpoint(self.train_dir)

    def crop_flags(self) -> list:
        """`hemidiff-demos`'s point-cloud crop option, when the config or the options set one."""
        return ["--workspace-box", *self.workspace_box[0], *self.workspace_box[1]] if self.workspace_box else []

    def sampler_overrides(self) -> dict:
        """Sampler fields of the policy config given in the options (stored in the checkpoint by training; applied
        again at evaluation and in the router trace)."""
        fields = {"noise_scheduler_type": self.options.noise_scheduler,
                  "num_inference_steps": self.options.inference_steps}
        return {k: v for k, v in fields.items() if v is not None}

    def sampler_flags(self) -> list[str]:
        """`--policy.*` flags of `sampler_overrides`."""
        return [f"--policy.{k}={v}" for k, v in self.sampler_overrides().items()]

    def env_config(self, perturbed: bool = False):
        """The evaluation env as lerobot-eval builds it from eval.json and the overrides (for the router trace), with
        the perturbation of stage 4 when `perturbed`."""
        from lerobot_hemidiff.env_config import BimanualEnvConfig

        fields = {k: v for k, v in self.eval["env"].items() if k != "type"}
        if perturbed:
            fields["perturbations"] = self.perturbation
        fields.update(task=self.task, difficulty=json.loads(self.difficulty) if self.difficulty.startswith("{")
                      else self.difficulty, modalities=self.modalities)
        if self.num_points:
            fields["num_points"] = self.num_points
        if self.workspace_box:
            fields["workspace_box"] = self.workspace_box
        return BimanualEnvConfig(**fields)


def parse_perturbation(text: str | None) -> dict | None:
    """`--perturbation`'s JSON as the env's `perturbations` dict (None: no perturbed evaluation)."""
    if text is None:
        return None
    try:
        value = json.loads(text)
    except json.JSONDecodeError as err:
        raise ValueError(f"--perturbation must be a JSON object of gym_bimanual perturbations, e.g. "
                         f"{CORRUPTED_CAMERA}, got {text!r}: {err}") from err
    if not isinstance(value, dict) or not value:
        raise ValueError(f"--perturbation must be a non-empty JSON object of gym_bimanual perturbations, e.g. "
                         f"{CORRUPTED_CAMERA}, got {text!r}")
    from gym_bimanual.perturbations import parse_perturbations

    parse_perturbations(value)  # raises naming an unknown perturbation or a bad setting
    return value


def last_checkpoint(train_dir: Path) -> Path:
    """The last checkpoint lerobot-train wrote under `train_dir` (what the evaluation and the router trace load)."""
    return Path(train_dir) / "checkpoints" / "last" / "pretrained_model"


def _lerobot_eval_seed() -> int:
    """lerobot-eval's `--seed` when its config gives none."""
    from dataclasses import fields

    from lerobot.configs.eval import EvalPipelineConfig

    return next(f.default for f in fields(EvalPipelineConfig) if f.name == "seed")


def difficulty_text(value) -> str:
    """A config's difficulty (a preset name or a dict of fields) as the command-line text of `--difficulty`."""
    return value if isinstance(value, str) else json.dumps(value, separators=(",", ":"))


def run_stage(stage: str, cmd: list) -> None:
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
        BIN / "hemidiff-demos", "--task", job.task, "--episodes", job.options.episodes, "--root", data,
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
    checkpoint = last_checkpoint(train_dir)
    if (checkpoint / "train_config.json").exists():
        return [BIN / "lerobot-train", f"--config_path={checkpoint / 'train_config.json'}", "--resume=true"]
    o = job.options
    overrides = (("--steps", o.steps), ("--batch_size", o.batch_size), ("--num_workers", o.num_workers),
                 ("--seed", o.seed), ("--policy.down_dims", o.down_dims),
                 ("--policy.prediction_type", o.prediction_type))
    return [
        BIN / "lerobot-train", f"--config_path={Path(o.config_dir) / 'train.json'}",
        f"--dataset.repo_id=local/{job.task.lower()}", f"--dataset.root={data}", f"--output_dir={train_dir}",
        f"--policy.modalities={json.dumps(job.policy_modalities)}", f"--save_freq={o.save_freq or job.steps}",
        *(f"{flag}={value}" for flag, value in overrides if value is not None), *job.sampler_flags(),
    ]


def eval_command(job: MainJob, checkpoint: Path, eval_dir: Path, perturbed: bool = False) -> list:
    """The `lerobot-eval` call of stage 3 (of stage 4, on the same seeds, when `perturbed`), with the demonstrations'
    sensor settings."""
    o = job.options
    cmd = [
        BIN / "lerobot-eval", f"--config_path={Path(o.config_dir) / 'eval.json'}", f"--policy.path={checkpoint}",
        "--policy.device=cpu", f"--env.task={job.task}", f"--env.difficulty={job.difficulty}",
        f"--env.modalities=[{','.join(job.modalities)}]", f"--output_dir={eval_dir}",
    ]
    if o.num_points:
        cmd.append(f"--env.num_points={o.num_points}")
    if o.workspace_box:
        cmd.append(f"--env.workspace_box={json.dumps(job.workspace_box)}")
    if o.eval_episodes:
        cmd.append(f"--eval.n_episodes={o.eval_episodes}")
    if o.seed is not None:
        cmd.append(f"--seed={job.eval_seed}")
    if perturbed:
        cmd.append(f"--env.perturbations={json.dumps(job.perturbation)}")
    return [*cmd, *job.sampler_flags()]


def router_weights(job: MainJob, checkpoint: Path, out: Path) -> None:
    """Stage 5: one episode from the evaluation's first seed, nominal and (with a perturbation) perturbed; prints the
    mean router weights per arm of each and writes them per chunk to `out`/router_weights.json (and .png when
    matplotlib is installed)."""
    from lerobot_hemidiff.workflows import router_trace

    print(f"\n=== 5/5 router weights over one episode (seed {job.eval_seed})", flush=True)
    cases = {"nominal": router_trace.trace(job.env_config(), checkpoint, job.eval_seed, **job.sampler_overrides())}
    if job.perturbation:
        cases[perturbation_name(job)] = router_trace.trace(job.env_config(perturbed=True), checkpoint, job.eval_seed,
                                                           **job.sampler_overrides())
    out.mkdir(parents=True, exist_ok=True)
    (out / "router_weights.json").write_text(json.dumps(cases, indent=1))
    for case, episode in cases.items():
        print(f"{case}:\n{router_trace.describe(episode)}")
    try:
        router_trace.plot(cases, out / "router_weights.png", title=f"{job.task} ({job.difficulty})")
        print(f"router plot:  {out / 'router_weights.png'}")
    except ImportError:
        print(f"router plot:  not drawn (matplotlib is not installed: pip install 'lerobot_policy_hemidiff[bench]'); "
              f"weights per chunk in {out / 'router_weights.json'}")


def perturbation_name(job: MainJob) -> str:
    """The perturbed evaluation's name in the output, e.g. `lighting`."""
    return "+".join(job.perturbation)


def evaluate(job: MainJob, stage: str, eval_dir: Path, perturbed: bool = False) -> dict:
    """Run one evaluation stage unless its results are there (rerun with `force_eval`); its overall results."""
    info_file = eval_dir / "eval_info.json"
    if job.options.force_eval or not info_file.exists():
        if eval_dir.exists():
            shutil.rmtree(eval_dir)
        run_stage(stage, eval_command(job, job.checkpoint, eval_dir, perturbed))
    info = json.loads(info_file.read_text())
    return info.get("overall", info.get("aggregated", {}))


def success_line(overall: dict) -> str:
    success = overall.get("pc_success")
    return f"{success:.1f}%" if success is not None else f"(evaluation summary: {overall})"


def run(options: MainJobOptions) -> None:
    """The five stages, each skipped when its result is there (the evaluations rerun with `force_eval`), then a
    summary: success rates, checkpoint, first rollout video, results files."""
    job = MainJob(options)
    run_stage("1/5 scripted demonstrations", demo_command(job, job.data_dir))

    done = job.train_dir / "checkpoints" / f"{job.steps:06d}" / "pretrained_model" / "model.safetensors"
    if done.exists():
        print(f"\n=== 2/5 training: already done ({job.checkpoint})")
    else:
        run_stage("2/5 training HemiDiff (lerobot-train)", train_command(job, job.data_dir, job.train_dir))

    nominal = evaluate(job, "3/5 evaluation (lerobot-eval)", job.eval_dir)
    perturbed = None
    if job.perturbation:
        perturbed = evaluate(job, f"4/5 evaluation with a corrupted camera: {json.dumps(job.perturbation)} "
                             "(lerobot-eval, same seeds)", job.perturbed_eval_dir, perturbed=True)
    else:
        print("\n=== 4/5 corrupted-camera evaluation: skipped (no --perturbation)")

    videos = sorted((job.eval_dir / "videos").rglob("*.mp4")) if (job.eval_dir / "videos").exists() else []
    router_weights(job, job.checkpoint, videos[0].parent if videos else job.eval_dir)

    print("\n" + "=" * 60)
    print(f"task {job.task} ({job.difficulty}), {nominal.get('n_episodes', '?')} evaluation episodes")
    print(f"success rate: {success_line(nominal)}")
    if perturbed is not None:
        print(f"success rate, {perturbation_name(job)}: {success_line(perturbed)}")
    print(f"checkpoint:   {job.checkpoint}")
    print(f"rollout video: {videos[0] if videos else '(none written)'}")
    print(f"results:      {job.eval_dir / 'eval_info.json'}"
          + (f", {job.perturbed_eval_dir / 'eval_info.json'}" if perturbed is not None else ""))
