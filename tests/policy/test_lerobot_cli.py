"""The real LeRobot CLIs know `hemidiff`: help lists its fields; lerobot-train trains it on a LeRobotDataset."""

import os
import sys
from pathlib import Path

import bounded
import pytest
import torch
from tiny_dataset import write_tiny_dataset

BIN = Path(sys.executable).parent
ENV = {**os.environ, "HF_HUB_OFFLINE": "1", "WANDB_MODE": "disabled"}


def test_lerobot_train_help_lists_hemidiff_fields():
    out = bounded.run([BIN / "lerobot-train", "--policy.type=hemidiff", "--help"], env=ENV, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    for flag in ("--policy.router_mode", "--policy.experts", "--policy.left_arm_dims", "--policy.feature_concat",
                 "--policy.disabled_modalities", "--policy.noise_scheduler_type", "--policy.use_ema"):
        assert flag in out.stdout


@pytest.mark.slow
@pytest.mark.timeout(300)  # above its CLI run's own limit
def test_lerobot_train_trains_and_checkpoint_predicts(tmp_path):
    root = write_tiny_dataset(tmp_path / "data")
    out_dir = tmp_path / "train"
    cmd = [
        BIN / "lerobot-train", "--policy.type=hemidiff", "--dataset.repo_id=local/tiny", f"--dataset.root={root}",
        "--policy.push_to_hub=false", "--policy.device=cpu", "--policy.down_dims=[16,32]", "--policy.horizon=8",
        "--policy.n_action_steps=4", "--policy.num_train_timesteps=10", "--steps=3", "--batch_size=4",
        "--num_workers=0", "--save_freq=3", "--log_freq=1", f"--output_dir={out_dir}", "--wandb.enable=false",
    ]
    result = bounded.run(cmd, env=ENV, timeout=240)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "loss_router" in result.stdout + result.stderr
    checkpoint = out_dir / "checkpoints" / "last" / "pretrained_model"
    assert (checkpoint / "model.safetensors").exists()

    from lerobot.policies.factory import make_pre_post_processors

    from lerobot_hemidiff.modeling_hemidiff import HemiDiffPolicy

    policy = HemiDiffPolicy.from_pretrained(checkpoint)
    assert [s.name for s in policy.config.experts] == ["rgb", "pointcloud", "tactile"]
    pre, post = make_pre_post_processors(policy.config, pretrained_path=str(checkpoint))
    observation = {  # batched, as lerobot-eval's vector envs deliver them
        "observation.state": torch.zeros(1, 14),
        "observation.images.top": torch.rand(1, 3, 64, 64),
        "observation.pointcloud": torch.randn(1, 32, 6),
        "observation.tactile": torch.rand(1, 16, 16, 4),
    }
    action = post(policy.select_action(pre(observation)))
    assert action.shape == (1, 14) and torch.isfinite(action).all()
