"""Bad input through the real `lerobot-train` / `lerobot-eval` entry points reaches the user with the field or key,
the bad value and what is allowed (draccus would otherwise print only "Couldn't instantiate class HemiDiffConfig")."""

import json
import os
import sys

import bounded
import pytest
import torch
from helpers import input_features, tiny_config
from tiny_dataset import write_tiny_dataset

from lerobot_hemidiff.modeling_hemidiff import HemiDiffPolicy
from lerobot_hemidiff.processor_hemidiff import make_hemidiff_pre_post_processors

ENV = {**os.environ, "MUJOCO_GL": "egl", "HF_HUB_OFFLINE": "1", "WANDB_MODE": "disabled", "OMP_NUM_THREADS": "1"}
SEPARATOR = "=== next run ==="


def run_entry_points(runs: list[tuple[str, list[str]]]) -> list[str]:
    """Run each (module, argv) entry point's `main()` in one interpreter (imports are the slow part) and return what
    each run printed to stderr, as a user of the CLI would see it."""
    code = (
        "import sys, traceback, lerobot_hemidiff.env_config\n"
        "from importlib import import_module\n"
        f"for module, argv in {json.dumps(runs)}:\n"
        "    sys.argv = argv\n"
        "    try:\n"
        "        import_module(module).main()\n"
        "    except SystemExit as stop:\n"  # as the CLI: the exit code only, not the exception it handled
        "        print('exit', stop.code, file=sys.stderr)\n"
        "    except BaseException:\n"  # as the CLI: an uncaught exception prints its traceback
        "        traceback.print_exc()\n"
        f"    print({SEPARATOR!r}, file=sys.stderr, flush=True)\n"
    )
    result = bounded.run([sys.executable, "-c", code], env=ENV, timeout=200)
    outputs = result.stderr.split(SEPARATOR)[: len(runs)]
    assert len(outputs) == len(runs), result.stderr[-3000:]
    return outputs


def write_point_cloud_checkpoint(path) -> None:
    """A random-init HemiDiff policy with one point-cloud expert (32 points), saved with its processors."""
    config = tiny_config(input_features=input_features(images=0, pointcloud=True, tactile=False),
                         modalities=["pointcloud"], num_train_timesteps=2)
    torch.manual_seed(0)
    HemiDiffPolicy(config).save_pretrained(path)
    for pipeline in make_hemidiff_pre_post_processors(config, dataset_stats=None):
        pipeline.save_pretrained(path)


@pytest.mark.slow
def test_train_and_eval_report_bad_values_missing_modalities_and_observation_shapes(tmp_path):
    data = write_tiny_dataset(tmp_path / "data", episodes=2, frames=12,
                              keys=("observation.state", "observation.tactile", "action"))
    write_point_cloud_checkpoint(tmp_path / "policy")
    train = ["lerobot-train", "--policy.type=hemidiff", "--dataset.repo_id=local/tiny", f"--dataset.root={data}",
             "--policy.push_to_hub=false", "--policy.device=cpu", "--steps=1", "--batch_size=2", "--num_workers=0",
             "--wandb.enable=false"]
    evaluate = ["lerobot-eval", "--env.type=bimanual", "--env.task=LiftTray-v0", "--env.cameras=[top]",
                "--env.image_size=[48,64]", "--env.episode_length=2", f"--policy.path={tmp_path / 'policy'}",
                "--policy.device=cpu", "--eval.n_episodes=1", "--eval.batch_size=1"]
    runs = [
        ("lerobot.scripts.lerobot_train", [*train, "--policy.router_mode=fixd", f"--output_dir={tmp_path / 't1'}"]),
        ("lerobot.scripts.lerobot_train", [*train, "--policy.modalities=[sonar]", f"--output_dir={tmp_path / 't2'}"]),
        ("lerobot.scripts.lerobot_train",
         [*train, "--policy.modalities=[pointcloud]", f"--output_dir={tmp_path / 't3'}"]),
        ("lerobot.scripts.lerobot_eval", [*evaluate, "--env.modalities=[pointcloud]", "--policy.router_mode=fixd",
                                          f"--output_dir={tmp_path / 'e1'}"]),
        ("lerobot.scripts.lerobot_eval", [*evaluate, "--env.modalities=[pointcloud]", "--env.num_points=16",
                                          f"--output_dir={tmp_path / 'e2'}"]),
        ("lerobot.scripts.lerobot_eval", [*evaluate, "--env.modalities=[tactile]",
                                          f"--output_dir={tmp_path / 'e3'}"]),
    ]
    expected = [
        "`router_mode` must be one of ('asymmetric', 'global', 'uniform', 'fixed'), got 'fixd'.",
        "Unknown modality 'sonar' in `modalities`; known: ('rgb', 'pointcloud', 'semantic', 'tactile', 'state', "
        "'concat').",
        "`modalities` requests ['pointcloud'], which the dataset lacks: the dataset has modalities ['tactile', "
        "'state']",
        "`router_mode` must be one of ('asymmetric', 'global', 'uniform', 'fixed'), got 'fixd'.",
        "observation key 'observation.pointcloud': the policy was trained on shape (32, 6), the env gives (16, 6)",
        "missing observation key(s) ['observation.pointcloud'] that every expert needs",
    ]
    outputs = run_entry_points(runs)
    unreported = []
    for output, message, (_, argv) in zip(outputs, expected, runs, strict=True):
        if message not in output:
            unreported.append(argv[-2])
            print(f"{argv[-2]}: expected {message!r}, got:\n{output[-2000:]}")
    assert not unreported, f"not reported: {unreported}"
    assert not any("End of eval" in output or "End of training" in output for output in outputs)
    assert not (tmp_path / "t3" / "checkpoints").exists()
