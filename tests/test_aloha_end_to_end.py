"""HemiDiff on LeRobot's ALOHA simulation end to end, through the public CLIs (`benchmarks.aloha`'s micro protocol):
2 scripted demonstrations recorded as mp4, lerobot-train of HemiDiff for 2 steps, 1 lerobot-eval episode with
`--env.type=aloha`."""

import json
import sys

import bounded
import pytest

from benchmarks import aloha
from benchmarks.reproduce.stats import summarize


@pytest.mark.slow
@pytest.mark.timeout(660)  # above its CLI run's own limit
def test_scripted_aloha_demos_train_hemidiff_and_evaluate_with_lerobots_aloha_env(tmp_path, capsys):
    work, out = tmp_path / "work", tmp_path / "results"
    cmd = [sys.executable, "-m", "benchmarks.aloha", "--protocol", "aloha_micro", "--workdir", str(work),
           "--results", str(out)]
    done = bounded.run(cmd, timeout=600)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-4000:]

    data = work / "data" / "AlohaTransferCube-v0_2demos_480x640"
    info = json.loads((data / "meta" / "info.json").read_text())
    assert info["total_episodes"] == 2 and info["fps"] == 50
    assert info["features"]["observation.images.top"]["dtype"] == "video"
    assert info["features"]["observation.images.top"]["shape"][:2] == [480, 640]
    assert info["features"]["observation.state"]["shape"] == [14] and info["features"]["action"]["shape"] == [14]
    videos = [p for p in (data / "videos").rglob("*") if p.is_file()]
    assert len(videos) == 1 and videos[0].suffix == ".mp4"  # one camera, its episodes in one file (LeRobot v3)

    checkpoint = work / "train" / "hemidiff__AlohaTransferCube-v0" / "checkpoints" / "000002" / "pretrained_model"
    config = json.loads((checkpoint / "config.json").read_text())
    assert config["type"] == "hemidiff" and config["robot_description"] == "gym_aloha"
    assert [e["input_keys"] for e in config["experts"]] == [["observation.images.top"], []]

    eval_log = (work / "logs" / "eval_hemidiff__AlohaTransferCube-v0.log").read_text()
    assert "--env.type=aloha" in eval_log and "--env.task=AlohaTransferCube-v0" in eval_log
    ledger = json.loads((out / "ledger.json").read_text())
    cell = ledger["cells"]["AlohaTransferCube-v0"]["hemidiff"]
    assert cell["n"] == 1 and cell["seeds"] == [100000] and len(cell["per_episode"]) == 1
    assert cell["provenance"]["training"]["git_commit"] == cell["provenance"]["evaluation"]["git_commit"]
    assert "| hemidiff | " in (out / "report.md").read_text()

    # a rerun finds every cell in the ledger and runs nothing
    aloha.main(cmd[3:])
    rerun = capsys.readouterr().out
    assert rerun.startswith("# HemiDiff on LeRobot's ALOHA simulation") and "aloha: AlohaTransferCube" not in rerun


def test_an_unknown_aloha_task_is_named(tmp_path):
    protocol = json.loads((aloha.PROTOCOLS / "aloha_micro.json").read_text()) | {"tasks": ["AlohaFoo-v0"]}
    path = tmp_path / "aloha_bad.json"
    path.write_text(json.dumps(protocol))
    with pytest.raises(ValueError, match="unknown ALOHA task 'AlohaFoo-v0'"):
        aloha.load_protocol(str(path))


def test_the_report_pairs_hemidiff_with_each_baseline_per_task_and_pooled():
    protocol = json.loads((aloha.PROTOCOLS / "aloha_cpu.json").read_text())
    outcomes = {  # per task: hemidiff, act, diffusion on the same 4 seeds
        "AlohaTransferCube-v0": ([1, 1, 1, 0], [1, 0, 0, 0], [1, 1, 1, 0]),
        "AlohaInsertion-v0": ([1, 1, 0, 0], [0, 0, 0, 0], [0, 1, 0, 0]),
    }
    ledger = {"cells": {task: {m: {**summarize([bool(x) for x in o]), "per_episode": [bool(x) for x in o]}
                               for m, o in zip(("hemidiff", "act", "diffusion"), per_method, strict=True)}
                        for task, per_method in outcomes.items()}}
    rows = {(r["baseline"], r["task"]): r for r in aloha.paired(ledger, protocol["tasks"])}
    assert set(rows) == {(b, t) for b in ("act", "diffusion") for t in (*outcomes, "pooled")}
    assert (rows["act", "AlohaTransferCube-v0"]["a_only"], rows["act", "AlohaTransferCube-v0"]["b_only"]) == (2, 0)
    assert (rows["act", "pooled"]["a_only"], rows["act", "pooled"]["b_only"]) == (4, 0)
    assert rows["act", "pooled"]["p_value"] == pytest.approx(2 / 16)
    assert (rows["diffusion", "pooled"]["a_only"], rows["diffusion", "pooled"]["b_only"]) == (1, 0)
    text = aloha.report("aloha_cpu", protocol, ledger)
    assert "| hemidiff | 3/4 (75%" in text and "| act | pooled | 4 | 0 | 0.125 |" in text
    assert "LeRobot's ACT checkpoint 87.6%" in text


def test_the_seconds_per_training_step_are_read_from_lerobot_trains_last_logged_interval(tmp_path):
    log = tmp_path / "train.log"
    log.write_text("INFO step:10 smpl:320 loss:0.9 updt_s:1.250 data_s:0.050\nINFO step:20 smpl:640 loss:0.8 "
                   "updt_s:1.000 data_s:0.020 smp/s:31\n")
    assert aloha.seconds_per_step(log) == pytest.approx(1.02)
    log.write_text("no step logged\n")
    with pytest.raises(ValueError, match="logs no training step"):
        aloha.seconds_per_step(log)
