"""The runner's resumable steps, each a real CLI run: hemidiff-demos, lerobot-train, lerobot-eval."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

from .methods import METHODS, Method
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
    """A dataset of at least `episodes` scripted demos of `task` (all sensor modalities), shared by every method."""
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
                difficulty,
                "--seed",
                0,
                *sensor_args(protocol, "--", protocol["sensors"]["modalities"]),
            ],
            work / "logs" / f"demos_{task}_{difficulty}.log",
        )
    return root


def policy_flags(protocol: dict, method: Method, steps: int) -> list[str]:
    """The protocol's size flags for the method's policy type, then the method's own flags. LeRobot's own policies
    get `input_features` = state + the protocol's cameras (VQ-BeT counts every input feature as one token type)."""
    sized = [a.format(vqvae_steps=max(1, steps // 4)) for a in protocol["policy_args"][method.policy_type]]
    flags = [f"--policy.type={method.policy_type}", *sized, *method.flags]
    if method.policy_type != "hemidiff":
        s = protocol["sensors"]
        features = {"observation.state": {"type": "STATE", "shape": [14]}} | {
            f"observation.images.{cam}": {"type": "VISUAL", "shape": [3, *s["image_size"]]} for cam in s["cameras"]
        }
        flags.append(f"--policy.input_features={json.dumps(features)}")
    return flags


def train(work: Path, protocol: dict, method_name: str, task: str, setting: dict) -> tuple[Path, float | None]:
    """Train one (method, task) cell, resuming a crashed run; its final checkpoint and the seconds spent now (None:
    trained earlier, e.g. by the calibration)."""
    method, t = METHODS[method_name], protocol["train"]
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
            *policy_flags(protocol, method, steps),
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
    method, e = METHODS[method_name], protocol["eval"]
    settings = protocol["robustness"]["perturbations"][perturbation] if perturbation else None
    needs = {"occlusion_patch": "rgb", "viewpoint_shift": "rgb", "lighting": "rgb", "tactile_failure": "tactile"}
    extra = [needs[k] for k in settings or {} if k in needs]
    extra += [v["name"] for k, v in (settings or {}).items() if k == "drop_modality"]
    modalities = [m for m in protocol["sensors"]["modalities"] if m in set(method.modalities) | set(extra)]
    out = work / "eval" / f"{checkpoint.parent.parent.parent.name}__{perturbation or 'nominal'}_{episodes}eps"
    shutil.rmtree(out, ignore_errors=True)
    cmd = [
        BIN / "lerobot-eval",
        f"--policy.path={checkpoint}",
        "--env.type=bimanual",
        f"--env.task={task}",
        f"--env.difficulty={difficulty}",
        *sensor_args(protocol, "--env.", modalities),
        f"--eval.n_episodes={episodes}",
        "--eval.batch_size=1",
        f"--seed={e['seed']}",
        f"--policy.device={protocol['train']['device']}",
        f"--output_dir={out}",
    ]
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
