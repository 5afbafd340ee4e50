"""The one way a benchmark runs another program (`hemidiff-demos`, `lerobot-train`, `lerobot-eval`, ...).

Output goes to a log file (or nowhere), line by line, optionally through a callback that sees each line with the
time it arrived (`training_speed` times lerobot-train's logging windows that way); a failure raises with the command
and the last lines of its output.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

BIN = Path(sys.executable).parent
"""The virtual environment's scripts (`BIN / "lerobot-train"`)."""


class CommandFailed(RuntimeError):
    pass


@dataclass
class Finished:
    seconds: float
    tail: list[str]


def run(cmd: list, log: Path | None = None, env: dict | None = None, on_line: Callable[[str, float], None] | None = None,
        echo: bool = False, tail_lines: int = 30) -> Finished:
    """Run `cmd` to completion; stdout and stderr together go to `log` (appended) and `on_line(line, monotonic_time)`.

    `env` adds to this process's environment. Raises CommandFailed (command, exit code, output tail) on a non-zero
    exit.
    """
    cmd = [str(c) for c in cmd]
    if echo:
        print("$", " ".join(cmd), flush=True)
    tail: deque[str] = deque(maxlen=tail_lines)
    start = time.monotonic()
    if log is not None:
        log.parent.mkdir(parents=True, exist_ok=True)
    with open(log or os.devnull, "a") as sink, subprocess.Popen(
        cmd, env=os.environ | (env or {}), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        errors="replace",
    ) as proc:
        for line in proc.stdout:
            sink.write(line)
            tail.append(line)
            if on_line is not None:
                on_line(line, time.monotonic())
    if proc.returncode != 0:
        where = f" (log: {log})" if log else ""
        raise CommandFailed(f"exit {proc.returncode}{where}: {' '.join(cmd)}\n{''.join(tail)}")
    return Finished(time.monotonic() - start, list(tail))
