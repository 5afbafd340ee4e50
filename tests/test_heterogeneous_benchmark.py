"""benchmarks/heterogeneous.py: the budget mode's rate parsing from lerobot-train's log."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from heterogeneous import PROTOCOLS, seconds_per_step


def test_seconds_per_step_reads_the_last_logged_window(tmp_path):
    log = tmp_path / "train_rgb.log"
    log.write_text(
        "INFO 2026-12-13 07:00:00 ot_train.py:1 Creating dataset\n"
        "INFO 2026-12-13 07:00:10 ot_train.py:2 step:5 smpl:320 ep:4 epch:0.50 loss:1.020 grdn:3.1 lr:1.0e-05 "
        "updt_s:2.500 data_s:4.000\n"
        "INFO 2026-12-13 07:00:20 ot_train.py:2 step:10 smpl:640 ep:8 epch:1.00 loss:0.980 grdn:2.9 lr:2.0e-05 "
        "updt_s:1.250 data_s:0.500\n"
    )
    assert seconds_per_step(log) == pytest.approx(1.75)


def test_seconds_per_step_names_a_log_without_steps(tmp_path):
    log = tmp_path / "train_router.log"
    log.write_text("Traceback (most recent call last):\n  ...\n")
    with pytest.raises(RuntimeError, match="train_router.log has no lerobot-train step log"):
        seconds_per_step(log)


def test_every_protocol_names_its_loader_workers():
    assert all(isinstance(p["workers"], int) and p["workers"] >= 0 for p in PROTOCOLS.values())
