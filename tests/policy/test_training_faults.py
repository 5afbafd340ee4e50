"""A `lerobot-train` run of HemiDiff SIGKILLed after a checkpoint and resumed with `--resume=true` goes on from that
checkpoint: the resumed run's first update starts from the checkpoint's raw and EMA weights, EMA update count,
optimizer moments and learning-rate schedule exactly, and the run ends with the requested step count and EMA count;
for a multi-expert run and for router-only training of a composed checkpoint."""

import copy
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import bounded
import pytest
import torch
from helpers import tiny_config
from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata
from lerobot.scripts import lerobot_train
from lerobot.utils.feature_utils import dataset_to_policy_features
from safetensors.torch import load_file
from tiny_dataset import write_tiny_dataset

from lerobot_hemidiff.cli.compose import main as compose_main
from lerobot_hemidiff.modeling_hemidiff import HemiDiffPolicy
from lerobot_hemidiff.processor_hemidiff import make_hemidiff_pre_post_processors

BIN = Path(sys.executable).parent
ENV = {**os.environ, "MUJOCO_GL": "egl", "HF_HUB_OFFLINE": "1", "WANDB_MODE": "disabled", "OMP_NUM_THREADS": "1"}
STEPS = 6
KEYS = ("observation.state", "observation.tactile", "action")
TRAIN = ["--dataset.repo_id=local/tiny", "--policy.device=cpu", f"--steps={STEPS}", "--batch_size=2",
         "--num_workers=0", "--save_freq=2", "--log_freq=1", "--wandb.enable=false"]


def multi_expert(tmp_path: Path, data: Path) -> list[str]:
    """Flags of a fresh two-expert (state, tactile) HemiDiff."""
    return ["--policy.type=hemidiff", "--policy.push_to_hub=false", "--policy.modalities=[state,tactile]",
            "--policy.down_dims=[16,32]", "--policy.horizon=8", "--policy.n_action_steps=4",
            "--policy.num_train_timesteps=10"]


def router_only(tmp_path: Path, data: Path) -> list[str]:
    """Flags of router-only training on a checkpoint composed (hemidiff-compose) from a state and a tactile expert."""
    meta = LeRobotDatasetMetadata("local/tiny", root=data)
    features = {k: f for k, f in dataset_to_policy_features(meta.features).items() if k != "action"}
    experts = []
    for seed, modality in enumerate(("state", "tactile")):
        torch.manual_seed(seed)
        config = tiny_config(input_features=features, modalities=["state", "tactile"], train_experts=[modality])
        policy = HemiDiffPolicy(config)
        policy.save_pretrained(tmp_path / modality)
        for pipeline in make_hemidiff_pre_post_processors(policy.config, meta.stats):
            pipeline.save_pretrained(tmp_path / modality)
        experts += ["--expert", f"{modality}={tmp_path / modality}"]
    compose_main([*experts, "--reference-dataset", str(data), "--out", str(tmp_path / "composed")])
    return [f"--policy.path={tmp_path / 'composed'}", "--policy.train_router_only=true",
            "--policy.scheduler_warmup_steps=0"]


def train_until_killed(cmd: list, log: Path, out_dir: Path) -> Path:
    """Run `cmd` and SIGKILL it as soon as its first checkpoint is whole; that checkpoint's directory."""
    # `last` is linked after a checkpoint is written whole: killing before that leaves no checkpoint to resume
    last = out_dir / "checkpoints" / "last"
    with bounded.started(cmd, stdout=log.open("w"), stderr=subprocess.STDOUT, env=ENV) as proc:
        deadline = time.monotonic() + 200
        while not (last / "training_state" / "training_step.json").exists() and proc.poll() is None:
            assert time.monotonic() < deadline, log.read_text()[-3000:]
            time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)
        assert proc.wait(timeout=30) == -signal.SIGKILL, log.read_text()[-3000:]
    return last.resolve()


def resume_in_process(config: Path, monkeypatch) -> tuple[dict, int]:
    """Resume lerobot-train from `config` in this process; what its first update started from (policy state,
    optimizer state, names of the optimised parameters in the optimizer's order, scheduler state) and how many
    updates it made."""
    first, updates = {}, []
    update_policy = lerobot_train.update_policy

    def spy(train_metrics, policy, batch, optimizer, *args, lr_scheduler=None, **kwargs):
        if not updates:
            names = {id(p): name for name, p in policy.named_parameters()}
            first.update(
                state={k: v.clone() for k, v in policy.state_dict().items()},
                optimizer=copy.deepcopy(optimizer.state_dict()),
                params=[names[id(p)] for group in optimizer.param_groups for p in group["params"]],
                shapes=[tuple(p.shape) for group in optimizer.param_groups for p in group["params"]],
                scheduler=lr_scheduler.state_dict(),
            )
        updates.append(1)
        return update_policy(train_metrics, policy, batch, optimizer, *args, lr_scheduler=lr_scheduler, **kwargs)

    monkeypatch.setattr(lerobot_train, "update_policy", spy)
    monkeypatch.setattr(sys, "argv", ["lerobot-train", f"--config_path={config}", "--resume=true"])
    lerobot_train.train()
    return first, len(updates)


def training_step(checkpoint: Path) -> int:
    return json.loads((checkpoint / "training_state" / "training_step.json").read_text())["step"]


@pytest.mark.slow
@pytest.mark.parametrize("flags", [multi_expert, router_only])
def test_a_killed_training_run_resumes_from_its_checkpoint_exactly(tmp_path, monkeypatch, flags):
    data = write_tiny_dataset(tmp_path / "data", episodes=2, frames=12, keys=KEYS)
    out_dir = tmp_path / "train"
    cmd = [BIN / "lerobot-train", *flags(tmp_path, data), f"--dataset.root={data}", f"--output_dir={out_dir}", *TRAIN]
    checkpoint = train_until_killed(cmd, tmp_path / "first.txt", out_dir)
    killed_at = training_step(checkpoint)
    assert 2 <= killed_at < STEPS

    start, updates = resume_in_process(checkpoint / "pretrained_model" / "train_config.json", monkeypatch)
    assert updates == STEPS - killed_at  # it went on from the checkpoint, not from 0
    # weights: raw and EMA copies (which differ after 2 updates), and the EMA update count, as saved
    saved = load_file(checkpoint / "pretrained_model" / "model.safetensors")
    assert int(saved["ema_updates"]) == int(start["state"]["ema_updates"]) == killed_at
    differing = [k for k, v in saved.items() if not torch.equal(start["state"][k], v)]
    assert not differing, differing
    trained = [k for k in start["params"] if k.replace("model.", "ema_model.", 1) in saved]
    assert any(not torch.equal(saved[k], saved[k.replace("model.", "ema_model.", 1)]) for k in trained)
    # optimizer: one Adam state per optimised parameter, of its shape, as saved after `killed_at` steps
    moments = load_file(checkpoint / "training_state" / "optimizer_state.safetensors")
    state = start["optimizer"]["state"]
    assert sorted(state) == list(range(len(start["params"])))
    for i, shape in enumerate(start["shapes"]):
        assert state[i]["exp_avg"].shape == shape, start["params"][i]
        for field in ("exp_avg", "exp_avg_sq", "step"):
            assert torch.equal(state[i][field], moments[f"state/{i}/{field}"]), (start["params"][i], field)
        assert int(state[i]["step"]) == killed_at
    schedule = json.loads((checkpoint / "training_state" / "scheduler_state.json").read_text())
    assert start["scheduler"]["last_epoch"] == schedule["last_epoch"] == killed_at
    assert start["scheduler"]["_last_lr"] == schedule["_last_lr"]
    assert start["optimizer"]["param_groups"][0]["lr"] == schedule["_last_lr"][0]

    last = out_dir / "checkpoints" / "last" / "pretrained_model"
    assert training_step(last.parent) == STEPS
    assert int(load_file(last / "model.safetensors")["ema_updates"]) == STEPS
    policy = HemiDiffPolicy.from_pretrained(last)
    if policy.config.train_router_only:
        assert start["params"] and all(name.startswith("model.router.") for name in start["params"])
        composed = load_file(tmp_path / "composed" / "model.safetensors")
        final = load_file(last / "model.safetensors")
        assert all(torch.equal(final[k], v) for k, v in composed.items() if ".experts." in k)
    assert [s.name for s in policy.config.experts] == ["state", "tactile"]
    batch = {"observation.state": torch.zeros(1, 14), "observation.tactile": torch.rand(1, 16, 16, 4)}
    assert torch.isfinite(policy.eval().select_action(batch)).all()
