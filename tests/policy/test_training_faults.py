"""A `lerobot-train` run of HemiDiff SIGKILLed after a checkpoint and resumed with `--resume=true` ends with the
requested step count and a loadable checkpoint."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from tiny_dataset import write_tiny_dataset

from lerobot_hemidiff.modeling_hemidiff import HemiDiffPolicy

BIN = Path(sys.executable).parent
ENV = {**os.environ, "MUJOCO_GL": "egl", "HF_HUB_OFFLINE": "1", "WANDB_MODE": "disabled", "OMP_NUM_THREADS": "1"}
STEPS = 6


def checkpoint_step(out_dir: Path) -> int:
    state = out_dir / "checkpoints" / "last" / "training_state" / "training_step.json"
    return json.loads(state.read_text())["step"]


@pytest.mark.slow
def test_a_killed_training_run_resumes_to_the_same_step_count(tmp_path):
    data = write_tiny_dataset(tmp_path / "data", episodes=2, frames=12, keys=("observation.state", "action"))
    out_dir = tmp_path / "train"
    cmd = [BIN / "lerobot-train", "--policy.type=hemidiff", "--dataset.repo_id=local/tiny", f"--dataset.root={data}",
           "--policy.push_to_hub=false", "--policy.device=cpu", "--policy.modalities=[state]",
           "--policy.down_dims=[16,32]", "--policy.horizon=8", "--policy.n_action_steps=4",
           "--policy.num_train_timesteps=10", f"--steps={STEPS}", "--batch_size=2", "--num_workers=0",
           "--save_freq=2", "--log_freq=1", f"--output_dir={out_dir}", "--wandb.enable=false"]
    log = (tmp_path / "first.txt").open("w")
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=ENV)
    # `last` is linked after a checkpoint is written whole: killing before that leaves no checkpoint to resume
    first = out_dir / "checkpoints" / "last" / "training_state" / "training_step.json"
    deadline = time.monotonic() + 240
    while not first.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    assert proc.wait(timeout=30) == -signal.SIGKILL, (tmp_path / "first.txt").read_text()[-3000:]
    killed_at = checkpoint_step(out_dir)
    assert 2 <= killed_at < STEPS

    config = out_dir / "checkpoints" / "last" / "pretrained_model" / "train_config.json"
    resumed = subprocess.run([BIN / "lerobot-train", f"--config_path={config}", "--resume=true"],
                             capture_output=True, text=True, env=ENV, timeout=300, check=False)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert checkpoint_step(out_dir) == STEPS
    logged_steps = [line for line in (resumed.stdout + resumed.stderr).splitlines() if "loss_router" in line]
    assert len(logged_steps) == STEPS - killed_at, logged_steps  # it went on from the checkpoint, not from 0

    policy = HemiDiffPolicy.from_pretrained(out_dir / "checkpoints" / "last" / "pretrained_model")
    assert [s.name for s in policy.config.experts] == ["state"]
    batch = {"observation.state": torch.zeros(1, 14)}
    assert torch.isfinite(policy.eval().select_action(batch)).all()
