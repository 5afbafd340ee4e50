"""The project's CLIs report a bad option value with the option, the value and what is allowed."""

import pytest

from lerobot_hemidiff.cli import compose, demos, record


def test_hemidiff_record_reports_the_config_error_not_draccus_wrapper(tmp_path, capsys):
    assert record.main([f"--root={tmp_path / 'ds'}", "--controls=auto2"]) == 2
    err = capsys.readouterr().err
    assert "hemidiff-record: error: controls must be 'keyboard' or 'auto', got 'auto2'" in err
    assert "Couldn't instantiate" not in err


def test_hemidiff_demos_names_an_unknown_modality_difficulty_or_task(tmp_path):
    base = ["--episodes", "1", "--root", str(tmp_path / "ds"), "--task", "LiftTray-v0"]
    with pytest.raises(ValueError, match=r"unknown modalities \['sonar'\]; choose from \['rgb', 'pointcloud'"):
        demos.main([*base, "--modalities", "sonar"])
    with pytest.raises(ValueError, match=r"unknown difficulty 'extreme'; expected one of \['easy', 'hard', 'medium'\]"):
        demos.main([*base, "--difficulty", "extreme"])
    with pytest.raises(SystemExit, match=r"unknown task 'Lift-v0'; known tasks: \[.*'LiftTray-v0'"):
        demos.main([*base[:-2], "--task", "Lift-v0"])


def test_hemidiff_compose_names_a_bad_router_mode(capsys):
    with pytest.raises(SystemExit):
        compose.main(["--expert", "a=x", "--expert", "b=y", "--router-mode", "fixd", "--out", "o"])
    assert "argument --router-mode: invalid choice: 'fixd'" in capsys.readouterr().err
