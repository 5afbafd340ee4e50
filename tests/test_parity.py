"""benchmarks.reproduce.parity: the point-cloud ablation's variants are valid experts on clouds of their own size,
and a cell is evaluated under each asked perturbation once, beside its own nominal success."""

from __future__ import annotations

import json

import pytest

from benchmarks.reproduce import cells, parity
from benchmarks.reproduce.__main__ import load_protocol
from lerobot_hemidiff import ExpertSpec

PROTOCOL, _ = load_protocol("cpu")
SETTING = {"difficulty": "easy", "demos": 3, "steps": 2}
POINT_CLOUD_VARIANTS = [name for name in parity.VARIANTS if name.startswith("pointcloud_")]


def experts_of(flags: list[str]) -> list[dict]:
    return json.loads(next(f for f in flags if f.startswith("--policy.experts=")).split("=", 1)[1])


@pytest.mark.parametrize("name", POINT_CLOUD_VARIANTS)
def test_a_point_cloud_variant_is_one_valid_point_cloud_expert_sampling_no_more_points_than_the_env_gives(name):
    variant = parity.VARIANTS[name]
    protocol = parity.with_sensors(PROTOCOL, variant.sensors)
    [expert] = experts_of(parity.train_flags(protocol, variant, 0, 3))
    spec = ExpertSpec(**expert)  # validates every field
    assert spec.modality == "pointcloud" and variant.eval_flags == ("--policy.coordination_lambda=0",)
    assert (spec.num_points or 0) <= protocol["sensors"]["num_points"]
    env_points = protocol["sensors"]["num_points"]
    assert f"--env.num_points={env_points}" in cells.sensor_args(protocol, "--env.", ["pointcloud"])


def test_only_variants_on_other_sensors_get_demos_of_their_own():
    def name(variant):
        return parity.dataset_name("LiftTray-v0", SETTING, parity.VARIANTS[variant].sensors)

    assert name("pointcloud_all_128") is None and parity.with_sensors(PROTOCOL, {}) is PROTOCOL
    assert name("pointcloud_dp3") == "LiftTray-v0_easy_1024points"
    assert name("pointcloud_env_crop_512_96x128") == "LiftTray-v0_easy_512points_above_table_96x128"
    assert parity.with_sensors(PROTOCOL, {"num_points": 1024})["sensors"] == {**PROTOCOL["sensors"], "num_points": 1024}
    assert name("pointcloud_env_crop_512_wrists") == "LiftTray-v0_easy_512points_above_table_top+left_wrist+right_wrist"
    assert name("diffusion_wrists") == "LiftTray-v0_easy_top+left_wrist+right_wrist"
    with pytest.raises(ValueError, match="not \\['fps'\\]"):
        parity.with_sensors(PROTOCOL, {"fps": 20})


def test_an_env_cropped_variant_records_and_evaluates_with_the_env_cropping_above_the_table_before_sampling():
    variant = parity.VARIANTS["pointcloud_env_crop_128"]
    protocol = parity.with_sensors(PROTOCOL, variant.sensors)
    box = parity.ABOVE_TABLE
    demos = [str(a) for a in cells.sensor_args(protocol, "--", ["pointcloud"])]
    assert demos[demos.index("--workspace-box") + 1:] == [str(v) for v in [*box[0], *box[1]]]
    evaluation = cells.sensor_args(protocol, "--env.", ["pointcloud"])
    assert evaluation[-1] == f"--env.workspace_box={json.dumps(box, separators=(',', ':'))}"
    from lerobot_hemidiff.env_config import BimanualEnvConfig

    assert BimanualEnvConfig(workspace_box=json.loads(evaluation[-1].split("=", 1)[1])).workspace_box == box
    [expert] = experts_of(parity.train_flags(protocol, variant, 0, 3))
    assert expert == {"name": "pointcloud", "modality": "pointcloud", "point_channels": "xyz"}
    assert not any(a.startswith("--env.workspace_box") for a in cells.sensor_args(PROTOCOL, "--env.", ["pointcloud"]))
    dp3 = experts_of(parity.train_flags(PROTOCOL, parity.VARIANTS["pointcloud_dp3"], 0, 3))[0]
    assert dp3["workspace_box"][0][2] > 0 and dp3["point_channels"] == "xyz" and dp3["num_points"] == 512
    assert "workspace_box" in experts_of(parity.train_flags(PROTOCOL, parity.VARIANTS["pointcloud_dp3_table"], 0, 3))[0]


def test_the_wrist_camera_variants_record_evaluate_and_read_every_camera():
    cameras = ["top", "left_wrist", "right_wrist"]
    for name in ("pointcloud_env_crop_512_wrists", "diffusion_wrists"):
        protocol = parity.with_sensors(PROTOCOL, parity.VARIANTS[name].sensors)
        demos = [str(a) for a in cells.sensor_args(protocol, "--", ["rgb", "pointcloud"])]
        assert demos[demos.index("--cameras") + 1:demos.index("--image-size")] == cameras
        assert "--env.cameras=[top,left_wrist,right_wrist]" in cells.sensor_args(protocol, "--env.", ["rgb"])
    protocol = parity.with_sensors(PROTOCOL, parity.VARIANTS["diffusion_wrists"].sensors)
    flags = parity.train_flags(protocol, parity.VARIANTS["diffusion_wrists"], 0, 3)
    features = json.loads(next(f for f in flags if f.startswith("--policy.input_features=")).split("=", 1)[1])
    assert sorted(features) == ["observation.images." + c for c in sorted(cameras)] + ["observation.state"]


def test_a_cell_is_evaluated_nominally_then_under_each_missing_perturbation_and_keeps_what_it_has(tmp_path,
                                                                                                 monkeypatch):
    evaluated, trained = [], []
    monkeypatch.setattr(cells, "demos", lambda work, protocol, task, difficulty, n, name=None: tmp_path / str(name))
    monkeypatch.setattr(cells, "lerobot_train", lambda work, protocol, out, steps, flags, data: trained.append(
        (protocol["sensors"]["num_points"], data.name)) or (out / "ckpt", None))

    def run_eval(work, protocol, task, checkpoint, difficulty, episodes, *, label, modalities, flags, perturbation):
        evaluated.append(perturbation)
        outcome = [True, False] if perturbation is None else [False, False]
        return {"successes": sum(outcome), "n": 2, "per_episode": outcome}

    monkeypatch.setattr(cells, "run_eval", run_eval)
    cell = parity.run_cell(tmp_path, PROTOCOL, "pointcloud_dp3", 0, "LiftTray-v0", SETTING, ["lighting"])
    assert evaluated == [None, "lighting"] and trained == [(1024, "LiftTray-v0_easy_1024points")]
    assert cell["successes"] == 1 and cell["perturbed"]["lighting"]["successes"] == 0
    assert not parity.missing(cell, SETTING, ["lighting"]) and parity.missing(cell, SETTING, ["lighting", "occlusion"])
    assert parity.missing(cell, {**SETTING, "steps": 3}, [])
    again = parity.run_cell(tmp_path, PROTOCOL, "pointcloud_dp3", 0, "LiftTray-v0", SETTING, ["lighting", "occlusion"],
                            cell)
    assert evaluated == [None, "lighting", "occlusion"] and set(again["perturbed"]) == {"lighting", "occlusion"}
    report = parity.markdown({"protocol": "cpu", "cells": {"pointcloud_dp3": {"0": again}}})
    assert "| lighting | 0/2 (nominal 1/2) | 0 vs 1 of 2: 0 / 1, p=1 |" in report


def test_a_variant_on_other_cameras_is_paired_with_lerobot_diffusion_on_the_same_cameras_too():
    def cell(outcome):
        return {"successes": sum(outcome), "n": 4, "per_episode": outcome}

    ledger = {"protocol": "cpu", "cells": {
        "diffusion": {"0": cell([True, True, True, False])},
        "diffusion_wrists": {"0": cell([True, True, True, True])},
        "pointcloud_env_crop_512_wrists": {"0": cell([True, False, False, True])},
    }}
    report = parity.markdown(ledger)
    label = parity.VARIANTS["pointcloud_env_crop_512_wrists"].label
    reference = parity.VARIANTS["diffusion_wrists"].label
    assert f"| {label} | 1 / 2, p=1 | 2 vs 3 of 4: 1 / 2, p=1 |" in report
    assert f"| {label} | {reference} | 0 / 2, p=0.5 | 2 vs 4 of 4: 0 / 2, p=0.5 |" in report
    del ledger["cells"]["diffusion_wrists"]
    assert "on the variant's own cameras" not in parity.markdown(ledger)
