"""When, at what commit and under what load each run behind a ledger cell happened.

A cell's `provenance` holds two records: `evaluation` (its lerobot-eval or in-process rollout) and `training` (the
run that made its checkpoint). A training's record is written next to its checkpoint when the run finishes
(`TRAINING_RECORD`) and read back whenever a cell reuses that checkpoint, so a checkpoint trained by an earlier
invocation keeps the commit and time it was trained at.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from .. import provenance

TRAINING_RECORD = "reproduce_training.json"
"""The file, in a checkpoint's folder, that records the run that made it."""
CODE = {"git_commit": provenance.git_commit(), "git_dirty": provenance.git_dirty()}
"""The commit of the code this process runs (read once, at import: the runner's CLIs are forked from a server that
imported the project when the runner started)."""


class Span:
    """One run: the clock and load average when it starts (`Span()`), its record when it ends (`finish`)."""

    def __init__(self) -> None:
        self.started_at, self.started, self.load_before = provenance.now(), time.monotonic(), provenance.load_average()

    def finish(self, **extra) -> dict:
        """{git_commit, git_dirty, started_at, finished_at, seconds, load_average_before/after} plus `extra`."""
        return {
            **CODE, "started_at": self.started_at, "finished_at": provenance.now(),
            "seconds": round(time.monotonic() - self.started, 1),
            "load_average_before": self.load_before, "load_average_after": provenance.load_average(), **extra,
        }


def write_training(checkpoint: Path, record: dict) -> None:
    """Record, next to `checkpoint`, the run (`Span.finish()`) that made it."""
    (checkpoint / TRAINING_RECORD).write_text(json.dumps(record, indent=2))


def read_training(checkpoint: Path) -> dict | None:
    """The record of the run that made `checkpoint` (None: made before records were kept, or not by this runner)."""
    path = checkpoint / TRAINING_RECORD
    return json.loads(path.read_text()) if path.exists() else None


def cell(checkpoint: Path, evaluation: Span) -> dict:
    """A cell's `provenance`: its evaluation, ending now, and the training of its checkpoint."""
    return {"evaluation": evaluation.finish(), "training": read_training(checkpoint)}
