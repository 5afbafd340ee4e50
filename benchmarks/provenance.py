"""What every benchmark run records about itself: the command, the checkout's git commit, package versions, the CPU
and the machine's load before and after.

Read-only: it runs `git rev-parse` and `git status`, never anything that writes to the repository. Standard library
only, so a script run as a file (`python benchmarks/x.py`, `from provenance import ...`) can use it as well as the
package (`python -m benchmarks.x`, `from benchmarks import provenance`).

    run = provenance.start("env_speed", sys.argv[1:])   # load average and clock at the start
    ...                                                  # the measurement
    section = schema.section(..., provenance=run.finish())   # + load average after, wall seconds
"""

from __future__ import annotations

import os
import platform
import shlex
import subprocess
import time
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("lerobot_policy_hemidiff", "lerobot", "torch", "mujoco", "gymnasium", "diffusers", "numpy")
"""The distributions whose versions a result records (absent ones are recorded as None)."""
MACHINE = f"{platform.machine()}, {os.cpu_count()} CPU cores, no GPU"


def git_commit() -> str:
    """The short commit of the checkout the benchmark runs from ('' outside a git checkout)."""
    return _git("rev-parse", "--short", "HEAD")


def git_dirty() -> bool | None:
    """Whether tracked files differ from that commit (None outside a git checkout)."""
    if not git_commit():
        return None
    return bool(_git("status", "--porcelain", "--untracked-files=no"))


def _git(*args: str) -> str:
    done = subprocess.run(["git", *args], capture_output=True, text=True, check=False, cwd=ROOT)
    return done.stdout.strip() if done.returncode == 0 else ""


def package_versions(names: tuple[str, ...] = PACKAGES) -> dict[str, str | None]:
    versions = {}
    for name in names:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def cpu() -> dict:
    """CPU model (from /proc/cpuinfo where there is one), core count and architecture."""
    model = platform.processor()
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.exists():
        model = next((line.split(":", 1)[1].strip() for line in cpuinfo.read_text().splitlines()
                      if line.startswith("model name")), model)
    return {"model": model, "cores": os.cpu_count(), "arch": platform.machine()}


def shell_join(words: list[str]) -> str:
    """`words` as one shell command, each word quoted as `shlex.quote` quotes it, except that a word holding a single
    quote and nothing special inside double quotes is double-quoted (`"run 12's"`, not `'run 12'"'"'s'`)."""
    return " ".join(f'"{w}"' if "'" in w and not set(w) & set('"\\$`!') else shlex.quote(w) for w in words)


def readable_command(command: str) -> str:
    """A recorded command with its words quoted as `shell_join` quotes them; one that `shlex.join` did not write
    (typed by hand, or not shell words at all) as it is."""
    try:
        words = shlex.split(command)
    except ValueError:
        return command
    return shell_join(words) if shlex.join(words) == command else command


def command_line(module: str, argv: list[str]) -> str:
    """The command that reproduces a run of `benchmarks/<module>.py` from the repository root."""
    return shell_join(["python", "-m", f"benchmarks.{module}", *argv])


@dataclass
class Run:
    """One benchmark invocation: started by `start`, described by `finish`."""

    command: str
    load_before: list[float]
    started: float = field(default_factory=time.monotonic)
    started_at: str = field(default_factory=lambda: now())
    commit: str = field(default_factory=git_commit)
    dirty: bool | None = field(default_factory=git_dirty)

    def finish(self, **extra) -> dict:
        """The provenance record of the run so far (the schema's `provenance` field); `extra` adds to it."""
        return {
            "command": self.command, "git_commit": self.commit, "git_dirty": self.dirty,
            "started_at": self.started_at, "wall_s": round(time.monotonic() - self.started, 1),
            "packages": package_versions(), "cpu": cpu(),
            "load_average_before": self.load_before, "load_average_after": load_average(), **extra,
        }


def start(suite: str, argv: list[str], module: str | None = None) -> Run:
    """A run of `benchmarks/<module>.py` (default: named as its suite) with command-line arguments `argv`."""
    return Run(command_line(module or suite, argv), load_average())


def load_average() -> list[float]:
    """The machine's 1-, 5- and 15-minute load averages."""
    return [round(x, 2) for x in os.getloadavg()]


def now() -> str:
    """The local time as the results record it (ISO 8601 with the UTC offset)."""
    return time.strftime("%Y-%m-%dT%H:%M:%S%z")
