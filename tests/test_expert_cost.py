"""benchmarks.expert_cost: a variant whose checkpoint is missing is named as skipped, never timed from another's."""

from __future__ import annotations

import json

from benchmarks import expert_cost


def test_variants_without_a_trained_checkpoint_are_skipped_and_named(tmp_path):
    expert_cost.main(["--variants", "diffusion", "pointcloud_env_crop_512_wrists", "--repeats", "1",
                      "--workdir", str(tmp_path / "work"), "--results", str(tmp_path / "results")])
    [section] = json.loads((tmp_path / "results" / "results.json").read_text())["sections"]
    assert section["rows"] == []
    assert "Skipped, no checkpoint: diffusion, pointcloud_env_crop_512_wrists." in section["notes"]
    assert section["settings"]["batch_size"] == 32 and len(section["extra"]["matmul_gflops"]) == 2
