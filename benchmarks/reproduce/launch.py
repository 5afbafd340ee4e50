"""Run a CLI module (`python -m <module> <args>`) in its own process without paying Python's and LeRobot's start-up.

Each run is a fresh process, forked from one server (multiprocessing's `forkserver`) that imported the CLIs once:
the child takes the caller's environment and working directory, sends its output to the log, sets `sys.argv` and
runs the module as `__main__`, exactly as `python -m` would. The server holds no thread, GL context or CUDA state
when it forks, so the child starts as clean as a new interpreter, with the imports done.
"""

from __future__ import annotations

import multiprocessing
import os
import runpy
import sys
import threading
from pathlib import Path

PRELOADED = (
    "lerobot.scripts.lerobot_train",
    "lerobot.scripts.lerobot_eval",
    "lerobot_policy_hemidiff",
    "lerobot_hemidiff.cli.demos",
    "lerobot_hemidiff.cli.compose",
)
"""What the server imports once: the runner's CLIs and the plugin they load."""

_context: multiprocessing.context.ForkServerContext | None = None
_lock = threading.Lock()


def _server() -> multiprocessing.context.ForkServerContext:
    """The forkserver context, its server started with the CLIs imported (once per process)."""
    global _context
    with _lock:
        if _context is None:
            context = multiprocessing.get_context("forkserver")
            context.set_forkserver_preload(list(PRELOADED))
            _context = context
        return _context


def _main(module: str, args: list[str], log: str, env: dict[str, str], cwd: str) -> None:
    """The child: the caller's environment, directory and argv, output appended to `log`, then `module` as
    `__main__`. Its exit status is the module's (SystemExit), or 1 with the traceback in the log."""
    os.environ.clear()
    os.environ.update(env)
    os.chdir(cwd)
    if "OMP_NUM_THREADS" in env:  # torch read the server's value at import
        import torch

        torch.set_num_threads(int(env["OMP_NUM_THREADS"]))
    fd = os.open(log, os.O_WRONLY | os.O_APPEND)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)
    sys.argv = [module, *args]
    runpy.run_module(module, run_name="__main__", alter_sys=True)


def run_module(module: str, args: list[str], log: Path) -> int:
    """Run `python -m module *args` as a child of the server, output appended to `log` (which must exist);
    its exit code (negative: killed by that signal)."""
    process = _server().Process(target=_main, args=(module, [str(a) for a in args], str(log), dict(os.environ),
                                                    os.getcwd()))
    process.start()
    process.join()
    return process.exitcode
