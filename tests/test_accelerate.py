"""Multi-process training of hemidiff through LeRobot's own path: `accelerate launch` + `lerobot-train`.

On CPU, `accelerate launch --cpu --num_processes 2` starts ONE process (its simple launcher needs MPI for more);
`--multi_gpu --num_processes 2` starts two through torchrun, and lerobot-train's `Accelerator(cpu=True)` (from
`--policy.device=cpu`) joins them with gloo (DistributedType.MULTI_CPU).
"""

import os
import re
import sys
from pathlib import Path

import bounded
import pytest
from tiny_dataset import write_tiny_dataset

BIN = Path(sys.executable).parent
ENV = {**os.environ, "HF_HUB_OFFLINE": "1", "WANDB_MODE": "disabled", "OMP_NUM_THREADS": "1"}


@pytest.mark.slow
@pytest.mark.timeout(300)  # above its CLI run's own limit
def test_two_process_cpu_accelerate_launch_trains_hemidiff_and_saves_a_checkpoint(tmp_path):
    root = write_tiny_dataset(tmp_path / "data")
    out_dir = tmp_path / "train"
    cmd = [
        BIN / "accelerate", "launch", "--multi_gpu", "--num_processes=2", "--num_machines=1", "--mixed_precision=no",
        "--dynamo_backend=no", "--main_process_port=0", BIN / "lerobot-train",
        "--policy.type=hemidiff", "--dataset.repo_id=local/tiny", f"--dataset.root={root}",
        "--policy.push_to_hub=false", "--policy.device=cpu", "--policy.down_dims=[16,32]", "--policy.horizon=8",
        "--policy.n_action_steps=4", "--policy.num_train_timesteps=10", "--policy.train_experts=[tactile]",
        "--steps=2", "--batch_size=2", "--num_workers=0", "--save_freq=2", "--log_freq=1",
        f"--output_dir={out_dir}", "--wandb.enable=false",
    ]
    result = bounded.run(cmd, env=ENV, timeout=240)
    log = result.stdout + result.stderr
    assert result.returncode == 0, log[-3000:]
    batch = re.search(r"effective batch size: (\d+)", log)
    assert batch and int(batch.group(1)) == 4, "two processes of batch 2 each"
    assert "loss_tactile" in log and "loss_rgb" not in log
    checkpoint = out_dir / "checkpoints" / "last" / "pretrained_model"
    assert (checkpoint / "model.safetensors").exists() and (checkpoint / "config.json").exists()

    from lerobot_hemidiff.modeling_hemidiff import HemiDiffPolicy

    assert HemiDiffPolicy.from_pretrained(checkpoint).expert_names == ["tactile"]
