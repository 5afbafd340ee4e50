"""`hemidiff-quickstart`: its stages get the same sensor settings (a policy must see at evaluation what it
was trained on), an unfinished training run is resumed rather than restarted, and the packaged configs are found
without the repository."""

import json
import sys
from pathlib import Path

import bounded
import pytest

from lerobot_hemidiff.cli import quickstart
from lerobot_hemidiff.workflows import main_job, router_trace


def job_of(tmp_path, *argv):
    return main_job.MainJob(quickstart.parse_args(["--workdir", str(tmp_path), *argv]))


def commands(tmp_path, *argv):
    job = job_of(tmp_path, *argv)
    data, train, ev = tmp_path / "data", tmp_path / "train", tmp_path / "eval"
    checkpoint = train / "checkpoints" / "last" / "pretrained_model"
    return (
        [str(c) for c in main_job.demo_command(job, data)],
        [str(c) for c in main_job.train_command(job, data, train)],
        [str(c) for c in main_job.eval_command(job, checkpoint, ev)],
    )


CONFIGS = main_job.CONFIG_DIR
TRAIN_CONFIG = json.loads((CONFIGS / "train.json").read_text())
EVAL_CONFIG = json.loads((CONFIGS / "eval.json").read_text())


def value(cmd, flag):
    return next(c.split("=", 1)[1] for c in cmd if c.startswith(flag + "="))


def test_demos_training_and_evaluation_share_the_sensor_settings(tmp_path):
    demos, train, evaluation = commands(tmp_path, "--num-points", "64", "--modalities", "pointcloud", "tactile",
                                        "--workspace-box", "-0.4", "-0.3", "0.01", "0.4", "0.3", "0.5")
    assert demos[demos.index("--num-points") + 1] == "64"
    box = demos[demos.index("--workspace-box") + 1 : demos.index("--workspace-box") + 7]
    assert [float(v) for v in box] == [-0.4, -0.3, 0.01, 0.4, 0.3, 0.5]
    assert demos[demos.index("--modalities") + 1 :] == ["pointcloud", "tactile"]
    assert json.loads(value(train, "--policy.modalities")) == ["pointcloud", "tactile"]
    assert value(train, "--dataset.root") == str(tmp_path / "data")
    assert value(evaluation, "--env.num_points") == "64"
    assert json.loads(value(evaluation, "--env.workspace_box")) == [[-0.4, -0.3, 0.01], [0.4, 0.3, 0.5]]
    assert value(evaluation, "--env.modalities") == "[pointcloud,tactile]"
    assert value(evaluation, "--policy.path") == str(tmp_path / "train" / "checkpoints" / "last" / "pretrained_model")


def test_state_only_runs_train_a_state_expert(tmp_path):
    _, train, evaluation = commands(tmp_path, "--modalities", "state")
    assert json.loads(value(train, "--policy.modalities")) == ["state"]
    assert value(evaluation, "--env.modalities") == "[]"


def test_an_unfinished_run_is_resumed(tmp_path):
    checkpoint = tmp_path / "train" / "checkpoints" / "last" / "pretrained_model"
    checkpoint.mkdir(parents=True)
    (checkpoint / "train_config.json").write_text("{}")
    _, train, _ = commands(tmp_path)
    assert train[1:] == [f"--config_path={checkpoint / 'train_config.json'}", "--resume=true"]


def test_the_stages_run_from_the_config_files_and_record_demos_with_the_evaluation_envs_settings(tmp_path):
    demos, train, evaluation = commands(tmp_path)
    assert value(train, "--config_path") == str(CONFIGS / "train.json")
    assert value(evaluation, "--config_path") == str(CONFIGS / "eval.json")
    env = EVAL_CONFIG["env"]
    assert demos[demos.index("--task") + 1] == env["task"] == value(evaluation, "--env.task")
    assert demos[demos.index("--difficulty") + 1] == main_job.difficulty_text(env["difficulty"])
    assert value(evaluation, "--env.difficulty") == main_job.difficulty_text(env["difficulty"])
    assert demos[demos.index("--num-points") + 1] == str(env["num_points"])
    assert demos[demos.index("--cameras") + 1 : demos.index("--image-size")] == env["cameras"]
    assert demos[demos.index("--image-size") + 1 : demos.index("--image-size") + 3] == [str(n) for n in env["image_size"]]
    assert "--workspace-box" not in demos  # lerobot-eval's env keeps its default crop too
    modalities = TRAIN_CONFIG["policy"]["modalities"]
    assert demos[demos.index("--modalities") + 1 :] == modalities
    assert value(evaluation, "--env.modalities") == f"[{','.join(modalities)}]"
    assert json.loads(value(train, "--policy.modalities")) == modalities
    # nothing the config files hold is repeated on the command line unless asked
    assert not any(c.startswith(("--steps=", "--batch_size=", "--policy.down_dims=", "--eval.n_episodes=")) for c in train + evaluation)


def test_another_task_starts_from_its_easy_preset(tmp_path):
    demos, _, evaluation = commands(tmp_path, "--task", "Handover-v0")
    assert demos[demos.index("--difficulty") + 1] == "easy" and value(evaluation, "--env.difficulty") == "easy"


def test_overrides_reach_every_stage_that_reads_them(tmp_path):
    _, train, evaluation = commands(tmp_path, "--noise-scheduler", "DDPM", "--inference-steps", "100",
                                    "--prediction-type", "epsilon", "--steps", "10", "--seed", "3",
                                    "--eval-episodes", "5")
    for cmd in (train, evaluation):
        assert value(cmd, "--policy.noise_scheduler_type") == "DDPM"
        assert value(cmd, "--policy.num_inference_steps") == "100"
    assert value(train, "--policy.prediction_type") == "epsilon" and value(train, "--steps") == "10"
    assert value(train, "--seed") == "3" and value(evaluation, "--seed") == str(3 + main_job.EVAL_SEED_OFFSET)
    assert value(evaluation, "--eval.n_episodes") == "5" and value(train, "--save_freq") == "10"


def test_a_config_dir_without_its_files_is_refused(tmp_path, capsys):
    with pytest.raises(SystemExit):
        quickstart.parse_args(["--config-dir", str(tmp_path)])
    assert f"--config-dir {tmp_path} has no train.json" in capsys.readouterr().err
    (tmp_path / "train.json").write_text("{}")
    with pytest.raises(ValueError, match=f"--config-dir {tmp_path} has no eval.json"):
        main_job.MainJob(main_job.MainJobOptions(config_dir=tmp_path))


def test_the_configs_are_package_data_read_from_any_working_directory(tmp_path):
    assert CONFIGS.parent.name == "workflows" and CONFIGS.parent.parent.name == "lerobot_hemidiff"
    found = bounded.run(
        [sys.executable, "-c", "from lerobot_hemidiff.workflows import main_job; "
         "print(main_job.MainJob(main_job.MainJobOptions()).train['policy']['type'])"],
        cwd=tmp_path, check=True, timeout=120)
    assert found.stdout.strip() == "hemidiff"
    given = tmp_path / "mine"
    given.mkdir()
    for name in main_job.CONFIG_FILES:
        (given / name).write_text((CONFIGS / name).read_text())
    _, train, evaluation = commands(tmp_path, "--config-dir", str(given))
    assert value(train, "--config_path") == str(given / "train.json")
    assert value(evaluation, "--config_path") == str(given / "eval.json")


def test_the_router_trace_episode_runs_on_the_evaluation_env_from_its_first_seed(tmp_path):
    argv = ["--num-points", "64", "--difficulty", "medium"]
    job = job_of(tmp_path, *argv)
    _, _, evaluation = commands(tmp_path, *argv)
    env = job.env_config()
    assert (env.task, env.difficulty, env.num_points) == (value(evaluation, "--env.task"), "medium", 64)
    assert env.modalities == TRAIN_CONFIG["policy"]["modalities"]
    assert (env.cameras, list(env.image_size)) == (EVAL_CONFIG["env"]["cameras"], EVAL_CONFIG["env"]["image_size"])
    assert job.eval_seed == EVAL_CONFIG["seed"]
    assert job_of(tmp_path, *argv, "--seed", "3").eval_seed == 3 + main_job.EVAL_SEED_OFFSET
    episode = {"router_weights_mean": {"left": {"pointcloud": 0.625, "tactile": 0.375},
                                       "right": {"pointcloud": 0.5, "tactile": 0.5}}}
    assert router_trace.describe(episode) == "left arm: pointcloud 0.62  tactile 0.38\nright arm: pointcloud 0.50  tactile 0.50"



def test_the_corrupted_camera_evaluation_runs_on_the_same_seeds_and_sensors_with_the_perturbation(tmp_path):
    job = job_of(tmp_path, "--seed", "3", "--num-points", "64")
    checkpoint = tmp_path / "ckpt"
    nominal = [str(c) for c in main_job.eval_command(job, checkpoint, tmp_path / "eval")]
    perturbed = [str(c) for c in main_job.eval_command(job, checkpoint, tmp_path / "eval_lit", perturbed=True)]
    assert json.loads(value(perturbed, "--env.perturbations")) == json.loads(main_job.CORRUPTED_CAMERA)
    assert [c for c in perturbed if not c.startswith(("--env.perturbations=", "--output_dir="))] == [
        c for c in nominal if not c.startswith("--output_dir=")]
    assert job.env_config(perturbed=True).perturbations == json.loads(main_job.CORRUPTED_CAMERA)
    assert job.env_config().perturbations is None
    # the default is the cpu protocol's lighting row
    protocol = json.loads((Path(__file__).resolve().parents[1] / "benchmarks" / "protocols" / "cpu.json").read_text())
    assert protocol["robustness"]["perturbations"]["lighting"] == json.loads(main_job.CORRUPTED_CAMERA)
    assert job_of(tmp_path, "--perturbation", "none").perturbation is None
    assert job_of(tmp_path, "--perturbation", '{"occlusion_patch": {"camera": "top"}}').perturbation == {
        "occlusion_patch": {"camera": "top"}}
    with pytest.raises(SystemExit):
        job_of(tmp_path, "--perturbation", '{"lightning": {}}')
