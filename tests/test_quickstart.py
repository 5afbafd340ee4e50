"""`hemidiff-quickstart`: the three stages get the same sensor settings (a policy must see at evaluation what it
was trained on), and an unfinished training run is resumed rather than restarted."""

import json

from lerobot_hemidiff.cli import quickstart


def commands(tmp_path, *argv):
    args = quickstart.parse_args(["--workdir", str(tmp_path), *argv])
    modalities = quickstart.sensor_modalities(args)
    data, train, ev = tmp_path / "data", tmp_path / "train", tmp_path / "eval"
    checkpoint = train / "checkpoints" / "last" / "pretrained_model"
    return (
        [str(c) for c in quickstart.demo_command(args, data, modalities)],
        [str(c) for c in quickstart.train_command(args, data, train, modalities)],
        [str(c) for c in quickstart.eval_command(args, checkpoint, ev, modalities)],
    )


def value(cmd, flag):
    return next(c.split("=", 1)[1] for c in cmd if c.startswith(flag + "="))


def test_demos_training_and_evaluation_share_the_sensor_settings(tmp_path):
    demos, train, evaluation = commands(tmp_path, "--num-points", "64", "--modalities", "pointcloud", "tactile",
                                        "--workspace-box", "-0.4", "-0.3", "0.01", "0.4", "0.3", "0.5")
    assert demos[demos.index("--num-points") + 1] == "64"
    box = demos[demos.index("--workspace-box") + 1 : demos.index("--workspace-box") + 7]
    assert [float(v) for v in box] == [-0.4, -0.3, 0.01, 0.4, 0.3, 0.5]
    assert demos[demos.index("--modalities") + 1 :] == ["pointcloud", "tactile"]
    assert value(train, "--policy.modalities") == "[pointcloud,tactile]"
    assert value(train, "--dataset.root") == str(tmp_path / "data")
    assert value(evaluation, "--env.num_points") == "64"
    assert json.loads(value(evaluation, "--env.workspace_box")) == [[-0.4, -0.3, 0.01], [0.4, 0.3, 0.5]]
    assert value(evaluation, "--env.modalities") == "[pointcloud,tactile]"
    assert value(evaluation, "--policy.path") == str(tmp_path / "train" / "checkpoints" / "last" / "pretrained_model")


def test_default_crop_drops_the_table_top_and_state_only_runs_train_a_state_expert(tmp_path):
    demos, _, _ = commands(tmp_path)
    assert float(demos[demos.index("--workspace-box") + 3]) > 0  # z minimum above the table top
    _, train, evaluation = commands(tmp_path, "--modalities", "state")
    assert value(train, "--policy.modalities") == "[state]"
    assert value(evaluation, "--env.modalities") == "[]"


def test_an_unfinished_run_is_resumed(tmp_path):
    checkpoint = tmp_path / "train" / "checkpoints" / "last" / "pretrained_model"
    checkpoint.mkdir(parents=True)
    (checkpoint / "train_config.json").write_text("{}")
    _, train, _ = commands(tmp_path)
    assert train[1:] == [f"--config_path={checkpoint / 'train_config.json'}", "--resume=true"]


def test_default_difficulty_is_the_main_jobs_for_lift_tray_and_easy_elsewhere(tmp_path):
    demos, _, evaluation = commands(tmp_path)
    assert json.loads(demos[demos.index("--difficulty") + 1]) == json.loads(quickstart.MAIN_JOB_DIFFICULTY)
    assert json.loads(value(evaluation, "--env.difficulty")) == json.loads(quickstart.MAIN_JOB_DIFFICULTY)
    demos, _, evaluation = commands(tmp_path, "--task", "Handover-v0")
    assert demos[demos.index("--difficulty") + 1] == "easy" and value(evaluation, "--env.difficulty") == "easy"


def test_training_and_evaluation_use_the_same_sampler_and_prediction_type(tmp_path):
    _, train, evaluation = commands(tmp_path)
    for cmd in (train, evaluation):
        assert value(cmd, "--policy.noise_scheduler_type") == "DDIM"
        assert value(cmd, "--policy.num_inference_steps") == "10"
    assert value(train, "--policy.prediction_type") == "sample"
    _, train, evaluation = commands(tmp_path, "--noise-scheduler", "DDPM", "--inference-steps", "100",
                                    "--prediction-type", "epsilon")
    for cmd in (train, evaluation):
        assert value(cmd, "--policy.noise_scheduler_type") == "DDPM"
        assert value(cmd, "--policy.num_inference_steps") == "100"
    assert value(train, "--policy.prediction_type") == "epsilon"
