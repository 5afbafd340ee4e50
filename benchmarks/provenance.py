"""What every benchmark run records about itself, and how it writes its results (JSON + Markdown)."""

from __future__ import annotations

import json
import os
import platform
import subprocess
from collections.abc import Callable
from pathlib import Path

MACHINE = f"{platform.machine()}, {os.cpu_count()} CPU cores, no GPU"


def git_commit() -> str:
    """The short commit of the checkout the benchmark runs from."""
    return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=False,
                          cwd=Path(__file__).parent).stdout.strip()


def write_results(out: Path, result: dict, markdown: Callable[[dict], str]) -> None:
    """`out`.json (the result) and `out`.md (its rendering), printing the Markdown."""
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(result, indent=2) + "\n")
    out.with_suffix(".md").write_text(markdown(result))
    print(markdown(result))
