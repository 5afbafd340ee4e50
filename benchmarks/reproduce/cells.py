"""The runner's resumable steps, each a real CLI run: hemidiff-demos, lerobot-train, lerobot-eval (in a process of
its own, forked with its imports done: `launch`)."""

from __future__ import annotations

import json
import shutil
import sys
import time
from pathlib import Path

from . import launch, records
from .methods import METHODS, eval_flags, modalities_of, trained_by
from .stats import summarize

ROOT = Path(__file__).resolve().parents[2]
"""The repository (protocol config paths are relative to it)."""
LEROBOT_TRAIN = (sys.executable, "-m", "lerobot.scripts.lerobot_train")
LEROBOT_EVAL = (sys.executable, "-m", "lerobot.scripts.lerobot_eval")
HEMIDIFF_DEMOS = (sys.executable, "-m", "lerobot_hemidiff.cli.demos")
"""The CLIs, run as modules of this interpreter (also where their console scripts are not on PATH)."""


def run(cmd: list, log: Path) -> float:
    """Run a CLI, `python -m <module> ...` of this interpreter, with its output in `log`; seconds taken. Raises with
    the log's tail on failure."""
    if tuple(cmd[:2]) != (sys.executable, "-m"):
        raise ValueError(f"the runner's CLIs run as `{sys.executable} -m <module> ...`, got {cmd[:3]}")
    log.parent.mkdir(parents=True, exist_ok=True)
    log.write_text("$ " + " ".join(map(str, cmd)) + "\n")
    start = time.monotonic()
    code = launch.run_module(str(cmd[2]), cmd[3:], log)
    if code:
        raise RuntimeError(f"{' '.join(map(str, cmd[:3]))} failed ({code}); see {log}:\n" + log.read_text()[-3000:])
    return time.monotonic() - start


def difficulty_arg(protocol: dict, task: str, name: str) -> str:
    """The `--difficulty` / `--env.difficulty` value of a difficulty named in a protocol: a preset name, or the JSON
    of the protocol's `difficulties[name][task]` (a dict of that task's difficulty fields)."""
    if name not in protocol.get("difficulties", {}):
        return name
    per_task = protocol["difficulties"][name]
    if task not in per_task:
        raise ValueError(f"protocol difficulty {name!r} has no fields for {task}; it defines {sorted(per_task)}")
    return json.dumps(per_task[task], separators=(",", ":"))


def sensor_args(protocol: dict, flag: str, modalities) -> list[str]:
    """The sensor settings of a protocol as `hemidiff-demos` (flag '--') or `lerobot-eval` (flag '--env.') options."""
    s = protocol["sensors"]
    box = s.get("workspace_box")  # the env's point-cloud crop, applied before its farthest-point sampling
    if flag == "--":
        return [
            "--modalities",
            *modalities,
            "--cameras",
            *s["cameras"],
            "--image-size",
            *s["image_size"],
            "--num-points",
            s["num_points"],
            *(["--workspace-box", *box[0], *box[1]] if box else []),
        ]
    return [
        f"--env.modalities=[{','.join(modalities)}]",
        f"--env.cameras=[{','.join(s['cameras'])}]",
        f"--env.image_size=[{','.join(map(str, s['image_size']))}]",
        f"--env.num_points={s['num_points']}",
        *([f"--env.workspace_box={json.dumps([list(box[0]), list(box[1])], separators=(',', ':'))}"] if box else []),
    ]


def demos(
    work: Path,
    protocol: dict,
    task: str,
    difficulty: str,
    episodes: int,
    modalities: list[str] | None = None,
    seed: int = 0,
    name: str | None = None,
) -> Path:
    """A dataset of at least `episodes` scripted demos of `task` from seed `seed` on (default: all the protocol's
    sensor modalities and the environment-state copy of the robot state, shared by every method), in
    `demos_dir(work, task, difficulty, name)`."""
    root = demos_dir(work, task, difficulty, name)
    name = root.name
    info = root / "meta" / "info.json"
    if not info.exists() or json.loads(info.read_text())["total_episodes"] < episodes:
        run(
            [
                *HEMIDIFF_DEMOS,
                "--task",
                task,
                "--episodes",
                episodes,
                "--root",
                root,
                "--repo-id",
                f"local/{name}",
                "--difficulty",
                difficulty_arg(protocol, task, difficulty),
                "--seed",
                seed,
                "--environment-state",
                *sensor_args(protocol, "--", modalities or protocol["sensors"]["modalities"]),
            ],
            work / "logs" / f"demos_{name}.log",
        )
    return root


def demos_dir(work: Path, task: str, difficulty: str, name: str | None = None) -> Path:
    """Where `demos` keeps a dataset: `name`, by default the one every method shares (`<task>_<difficulty>`)."""
    return work / "data" / (name or f"{task}_{difficulty}")


def config_path(protocol: dict, policy_type: str) -> Path:
    """The protocol's lerobot-train config (`configs/reproduce/<protocol>/<policy type>.json`): policy sizes,
    batch, loader workers, seed."""
    return ROOT / protocol["configs"][policy_type]


def policy_flags(protocol: dict, name: str, steps: int) -> list[str]:
    """The protocol's config for method `name`'s policy type, then the method's own flags. LeRobot's own policies
    get `input_features` = the state, plus the protocol's cameras when the method reads RGB, plus the
    environment-state copy for the blind baseline (VQ-BeT counts every input feature as one token type)."""
    method, s = METHODS[name], protocol["sensors"]
    modalities = json.dumps(list(modalities_of(name, tuple(s["modalities"]))))
    flags = [f"--config_path={config_path(protocol, method.policy_type)}",
             *(f.format(modalities=modalities) for f in method.flags)]
    if method.policy_type == "vqbet":
        flags.append(f"--policy.n_vqvae_training_steps={max(1, steps // 4)}")
    if method.policy_type != "hemidiff":
        features = {"observation.state": {"type": "STATE", "shape": [14]}}
        if "rgb" in modalities_of(name, tuple(s["modalities"])):
            features |= {
                f"observation.images.{cam}": {"type": "VISUAL", "shape": [3, *s["image_size"]]} for cam in s["cameras"]
            }
        if method.environment_state:
            features["observation.environment_state"] = {"type": "ENV", "shape": [14]}
        flags.append(f"--policy.input_features={json.dumps(features)}")
    return flags


def train_dir(work: Path, method_name: str, task: str, setting: dict) -> Path:
    """Where the checkpoint method `method_name` is evaluated on is trained for `task` under `setting`."""
    s = setting
    return work / "train" / f"{trained_by(method_name)}__{task}__{s['difficulty']}_{s['demos']}demos_{s['steps']}steps"


def final_checkpoint(out: Path, steps: int) -> Path:
    """The last checkpoint of a `steps`-step lerobot-train run in `out`."""
    return out / "checkpoints" / f"{steps:06d}" / "pretrained_model"


def training_steps(protocol: dict, method_name: str, setting: dict) -> int:
    """Steps of the training that makes method `method_name`'s checkpoint: the setting's, or the protocol's
    `router_retraining.steps` for a row that retrains another checkpoint's router."""
    method = METHODS[trained_by(method_name)]
    return protocol["router_retraining"]["steps"] if method.retrains_router_of else setting["steps"]


def trained(work: Path, protocol: dict, method_name: str, task: str, setting: dict) -> bool:
    """Whether `train` would return at once (that training has finished)."""
    steps = training_steps(protocol, method_name, setting)
    path = final_checkpoint(train_dir(work, method_name, task, setting), steps)
    return (path / "model.safetensors").exists()


def train(work: Path, protocol: dict, method_name: str, task: str, setting: dict) -> tuple[Path, float | None]:
    """Train the checkpoint method `method_name` is evaluated on for `task`, resuming a crashed run; its final
    checkpoint and the seconds spent now (None: trained earlier, e.g. by the calibration or another row). A row
    that retrains a router starts from its base method's checkpoint (trained first if needed), on the same demos,
    with the protocol's `router_retraining` corruptions."""
    method_name = trained_by(method_name)
    n, steps = setting["demos"], training_steps(protocol, method_name, setting)
    data = demos(work, protocol, task, setting["difficulty"], n)
    base = METHODS[method_name].retrains_router_of
    if base:
        r = protocol["router_retraining"]
        flags = [f"--policy.path={train(work, protocol, base, task, setting)[0]}", "--policy.train_router_only=true",
                 f"--policy.router_corruptions={json.dumps(r['corruptions'])}",
                 *training_fields(protocol, METHODS[base].policy_type)]
    else:
        flags = policy_flags(protocol, method_name, steps)
    flags.append(f"--dataset.episodes=[{','.join(map(str, range(n)))}]")
    return lerobot_train(work, protocol, train_dir(work, method_name, task, setting), steps, flags, data)


def lerobot_train(
    work: Path, protocol: dict, out: Path, steps: int, flags: list[str], data: Path
) -> tuple[Path, float | None]:
    """One lerobot-train run of `steps` steps on the dataset at `data` with `flags` (a `--config_path`, `--policy.*`,
    `--dataset.*`), in `out`, resuming a crashed run; its final checkpoint (with the run's record,
    `records.write_training`) and the seconds spent now (None: done earlier)."""
    t = protocol["train"]
    final = final_checkpoint(out, steps)
    if (final / "model.safetensors").exists():
        return final, None
    last = out / "checkpoints" / "last" / "pretrained_model" / "train_config.json"
    resumed = last.exists()
    if resumed:
        cmd = [*LEROBOT_TRAIN, f"--config_path={last}", "--resume=true"]
    else:
        shutil.rmtree(out, ignore_errors=True)
        cmd = [
            *LEROBOT_TRAIN,
            *flags,
            f"--dataset.repo_id=local/{data.name}",
            f"--dataset.root={data}",
            f"--policy.device={t['device']}",
            f"--steps={steps}",
            f"--save_freq={min(t['save_freq'], steps)}",
            f"--log_freq={min(100, max(1, steps // 2))}",
            f"--output_dir={out}",
        ]
    span, log = records.Span(), work / "logs" / f"train_{out.name}.log"
    seconds = round(run(cmd, log), 1)
    records.write_training(final, span.finish(log=str(log.relative_to(work)), resumed=resumed))
    return final, seconds


def training_fields(protocol: dict, policy_type: str) -> list[str]:
    """The training fields (not the policy) of the protocol's config for `policy_type` as flags: for runs that take
    their policy from `--policy.path` instead of a config file."""
    config = json.loads(config_path(protocol, policy_type).read_text())
    return [f"--{k}={json.dumps(v) if isinstance(v, (dict, list, bool)) else v}" for k, v in config.items()
            if k not in ("policy", "wandb")] + ["--wandb.enable=false"]


def evaluate(
    work: Path,
    protocol: dict,
    method_name: str,
    task: str,
    checkpoint: Path,
    difficulty: str,
    episodes: int,
    perturbation: str | None = None,
) -> dict:
    """lerobot-eval of method `method_name` on its checkpoint, on the protocol's fixed seeds (`run_eval`)."""
    method, sensors = METHODS[method_name], tuple(protocol["sensors"]["modalities"])
    return run_eval(
        work, protocol, task, checkpoint, difficulty, episodes,
        label=method_name,
        modalities=modalities_of(method_name, sensors),
        flags=eval_flags(method_name, sensors),
        environment_state=method.environment_state,
        perturbation=perturbation,
    )


def run_eval(
    work: Path,
    protocol: dict,
    task: str,
    checkpoint: Path,
    difficulty: str,
    episodes: int,
    *,
    label: str,
    modalities: tuple[str, ...],
    flags: list[str] = (),
    environment_state: bool = False,
    perturbation: str | None = None,
) -> dict:
    """lerobot-eval of one checkpoint (with `--policy.*` overrides `flags`) on the protocol's fixed seeds, the env
    observing `modalities` plus what a perturbation needs; per-episode successes and stages reached, and their
    summary."""
    e, sensors = protocol["eval"], tuple(protocol["sensors"]["modalities"])
    settings = protocol["robustness"]["perturbations"][perturbation] if perturbation else None
    needs = {"occlusion_patch": "rgb", "viewpoint_shift": "rgb", "lighting": "rgb", "tactile_failure": "tactile"}
    extra = [needs[k] for k in settings or {} if k in needs]
    extra += [v["name"] for k, v in (settings or {}).items() if k == "drop_modality"]
    observed = [m for m in sensors if m in set(modalities) | set(extra)]
    out = work / "eval" / f"{label}__{checkpoint.parent.parent.parent.name}__{perturbation or 'nominal'}_{episodes}eps"
    shutil.rmtree(out, ignore_errors=True)
    cmd = [
        *LEROBOT_EVAL,
        f"--policy.path={checkpoint}",
        *flags,
        "--env.type=bimanual",
        f"--env.task={task}",
        f"--env.difficulty={difficulty_arg(protocol, task, difficulty)}",
        *sensor_args(protocol, "--env.", observed),
        f"--eval.n_episodes={episodes}",
        "--eval.batch_size=1",
        f"--seed={e['seed']}",
        f"--policy.device={protocol['train']['device']}",
        f"--output_dir={out}",
    ]
    if environment_state:
        cmd.append("--env.environment_state=true")
    if e.get("episode_length"):
        cmd.append(f"--env.episode_length={e['episode_length']}")
    if e.get("render_size"):  # lerobot-eval's videos of the first episodes; smaller renders cost less
        cmd.append(f"--env.render_size=[{','.join(map(str, e['render_size']))}]")
    if settings:
        cmd.append(f"--env.perturbations={json.dumps(settings)}")
    span = records.Span()
    seconds = run(cmd, work / "logs" / f"eval_{out.name}.log")
    info = json.loads((out / "eval_info.json").read_text())
    metrics = [task_info["metrics"] for task_info in info["per_task"]]
    successes = [bool(s) for m in metrics for s in m["successes"]]
    max_rewards = [float(r) for m in metrics for r in m["max_rewards"]]
    stages = num_stages(task, difficulty_arg(protocol, task, difficulty))
    return {
        **summarize(successes),
        "per_episode": successes,
        "stage_per_episode": [stage_reached(r, stages) for r in max_rewards],
        "seeds": [e["seed"] + i for i in range(episodes)],
        "eval_seconds": round(seconds, 1),
        "episode_seconds": round(info["overall"]["eval_ep_s"], 2),
        "env_modalities": observed,
        "provenance": records.cell(checkpoint, span),
    }


def num_stages(task: str, difficulty: str) -> int:
    """Stages of `task` at a difficulty (a preset name or the JSON of its fields): Handover and OccludedRetrieve add
    a placing stage from medium on."""
    import gym_bimanual  # noqa: F401  (registers the tasks)
    import gymnasium as gym

    env = gym.make(f"gym_bimanual/{task}", modalities=(), difficulty=json.loads(difficulty) if difficulty.startswith("{") else difficulty)
    try:
        return env.unwrapped.num_stages
    finally:
        env.close()


def stage_reached(max_reward: float, stages: int) -> int:
    """The highest stage an episode reached, from its max staged reward (stage + progress) / (stages + 1); a success
    (reward 1) counts as stage `stages + 1`."""
    return min(stages + 1, int(max_reward * (stages + 1) + 1e-9))
