"""The runner's resumable steps, each a real CLI run: hemidiff-demos, lerobot-train, lerobot-eval."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

from .methods import METHODS, eval_flags, modalities_of, trained_by
from .stats import summarize

BIN = Path(sys.executable).parent


def run(cmd: list, log: Path) -> float:
    """Run a CLI with its output in `log`; seconds taken. Raises with the log's tail on failure."""
    log.parent.mkdir(parents=True, exist_ok=True)
    start = time.monotonic()
    with open(log, "w") as f:
        f.write("$ " + " ".join(map(str, cmd)) + "\n")
        f.flush()
        code = subprocess.run([str(c) for c in cmd], check=False, stdout=f, stderr=subprocess.STDOUT).returncode
    if code:
        raise RuntimeError(f"{Path(str(cmd[0])).name} failed ({code}); see {log}:\n" + log.read_text()[-3000:])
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
        ]
    return [
        f"--env.modalities=[{','.join(modalities)}]",
        f"--env.cameras=[{','.join(s['cameras'])}]",
        f"--env.image_size=[{','.join(map(str, s['image_size']))}]",
        f"--env.num_points={s['num_points']}",
    ]


def demos(work: Path, protocol: dict, task: str, difficulty: str, episodes: int) -> Path:
    """A dataset of at least `episodes` scripted demos of `task` (all sensor modalities and the environment-state
    copy of the robot state), shared by every method."""
    root = work / "data" / f"{task}_{difficulty}"
    info = root / "meta" / "info.json"
    if not info.exists() or json.loads(info.read_text())["total_episodes"] < episodes:
        run(
            [
                BIN / "hemidiff-demos",
                "--task",
                task,
                "--episodes",
                episodes,
                "--root",
                root,
                "--repo-id",
                f"local/{task}_{difficulty}",
                "--difficulty",
                difficulty_arg(protocol, task, difficulty),
                "--seed",
                0,
                "--environment-state",
                *sensor_args(protocol, "--", protocol["sensors"]["modalities"]),
            ],
            work / "logs" / f"demos_{task}_{difficulty}.log",
        )
    return root


def policy_flags(protocol: dict, name: str, steps: int) -> list[str]:
    """The protocol's size flags for method `name`'s policy type, then the method's own flags. LeRobot's own
    policies get `input_features` = the state, plus the protocol's cameras when the method reads RGB, plus the
    environment-state copy for the blind baseline (VQ-BeT counts every input feature as one token type)."""
    method, s = METHODS[name], protocol["sensors"]
    modalities = ",".join(modalities_of(name, tuple(s["modalities"])))
    sized = [a.format(vqvae_steps=max(1, steps // 4)) for a in protocol["policy_args"][method.policy_type]]
    flags = [f"--policy.type={method.policy_type}", *sized, *(f.format(modalities=modalities) for f in method.flags)]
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


def train(work: Path, protocol: dict, method_name: str, task: str, setting: dict) -> tuple[Path, float | None]:
    """Train the checkpoint method `method_name` is evaluated on for `task`, resuming a crashed run; its final
    checkpoint and the seconds spent now (None: trained earlier, e.g. by the calibration or another row)."""
    method_name, t = trained_by(method_name), protocol["train"]
    steps, difficulty, n = setting["steps"], setting["difficulty"], setting["demos"]
    data = demos(work, protocol, task, difficulty, n)
    out = work / "train" / f"{method_name}__{task}__{difficulty}_{n}demos_{steps}steps"
    final = out / "checkpoints" / f"{steps:06d}" / "pretrained_model"
    if (final / "model.safetensors").exists():
        return final, None
    last = out / "checkpoints" / "last" / "pretrained_model" / "train_config.json"
    if last.exists():
        cmd = [BIN / "lerobot-train", f"--config_path={last}", "--resume=true"]
    else:
        shutil.rmtree(out, ignore_errors=True)
        cmd = [
            BIN / "lerobot-train",
            *policy_flags(protocol, method_name, steps),
            f"--dataset.repo_id=local/{task}",
            f"--dataset.root={data}",
            f"--dataset.episodes=[{','.join(map(str, range(n)))}]",
            "--policy.push_to_hub=false",
            f"--policy.device={t['device']}",
            f"--steps={steps}",
            f"--batch_size={t['batch_size']}",
            f"--save_freq={min(t['save_freq'], steps)}",
            "--log_freq=100",
            f"--num_workers={t['num_workers']}",
            f"--seed={t['seed']}",
            "--wandb.enable=false",
            f"--output_dir={out}",
        ]
    return final, round(run(cmd, work / "logs" / f"train_{out.name}.log"), 1)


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
    """lerobot-eval of one checkpoint on the protocol's fixed seeds; per-episode successes and their summary."""
    method, e, sensors = METHODS[method_name], protocol["eval"], tuple(protocol["sensors"]["modalities"])
    settings = protocol["robustness"]["perturbations"][perturbation] if perturbation else None
    needs = {"occlusion_patch": "rgb", "viewpoint_shift": "rgb", "lighting": "rgb", "tactile_failure": "tactile"}
    extra = [needs[k] for k in settings or {} if k in needs]
    extra += [v["name"] for k, v in (settings or {}).items() if k == "drop_modality"]
    modalities = [m for m in sensors if m in set(modalities_of(method_name, sensors)) | set(extra)]
    out = work / "eval" / f"{method_name}__{task}__{checkpoint.parent.parent.parent.name}__{perturbation or 'nominal'}_{episodes}eps"
    shutil.rmtree(out, ignore_errors=True)
    cmd = [
        BIN / "lerobot-eval",
        f"--policy.path={checkpoint}",
        *eval_flags(method_name, sensors),
        "--env.type=bimanual",
        f"--env.task={task}",
        f"--env.difficulty={difficulty_arg(protocol, task, difficulty)}",
        *sensor_args(protocol, "--env.", modalities),
        f"--eval.n_episodes={episodes}",
        "--eval.batch_size=1",
        f"--seed={e['seed']}",
        f"--policy.device={protocol['train']['device']}",
        f"--output_dir={out}",
    ]
    if method.environment_state:
        cmd.append("--env.environment_state=true")
    if e.get("episode_length"):
        cmd.append(f"--env.episode_length={e['episode_length']}")
    if settings:
        cmd.append(f"--env.perturbations={json.dumps(settings)}")
    seconds = run(cmd, work / "logs" / f"eval_{out.name}.log")
    info = json.loads((out / "eval_info.json").read_text())
    successes = [bool(s) for task_info in info["per_task"] for s in task_info["metrics"]["successes"]]
    return {
        **summarize(successes),
        "per_episode": successes,
        "seeds": [e["seed"] + i for i in range(episodes)],
        "eval_seconds": round(seconds, 1),
        "env_modalities": modalities,
    }
