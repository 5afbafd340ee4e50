"""Subprocesses of the tests, bounded: none can hang a test or outlive it.

`run(cmd, timeout=...)` is `subprocess.run` with a kill switch. When the timeout passes, every Python process the
child started prints all its threads' stacks (faulthandler, on SIGABRT), every one of them is killed, and the test
fails at once with the output's tail: a hang reads as where it hung, not as the test's own pytest-timeout.
`started(cmd)` is the same for a child the test drives itself (`Popen`): leaving the block kills what still runs.

"Every process the child started" is found by a token in the environment that each descendant inherits, not by
process group or parentage: `torchrun` starts its ranks in sessions of their own, and an orphan's parent is init.
Give each child a timeout well under its test's pytest-timeout.
"""

from __future__ import annotations

import contextlib
import os
import resource
import signal
import subprocess
import uuid
from collections.abc import Iterator

import psutil
import pytest

TOKEN = "HEMIDIFF_TEST_CHILD"
"""The environment variable that marks a test's child and all its descendants."""
TAIL = 6000
"""Characters of the child's output kept in a failure message."""
STACKS_GRACE_S = 5.0
"""How long the processes have to print their stacks before they are killed."""

# An aborted child prints its stacks; it must not also write a core file.
resource.setrlimit(resource.RLIMIT_CORE, (0, resource.getrlimit(resource.RLIMIT_CORE)[1]))


def _marked(env: dict | None) -> tuple[dict, str]:
    token = uuid.uuid4().hex
    return {**(os.environ if env is None else env), TOKEN: token, "PYTHONFAULTHANDLER": "1"}, token


def processes(token: str) -> list[psutil.Process]:
    """The live processes whose environment carries `token`."""
    found = []
    for proc in psutil.process_iter():
        with contextlib.suppress(psutil.Error):
            if proc.environ().get(TOKEN) == token and proc.status() != psutil.STATUS_ZOMBIE:
                found.append(proc)
    return found


def kill_all(token: str, first: signal.Signals = signal.SIGKILL) -> None:
    """Send `first` to every process carrying `token`; after a grace period (for SIGABRT's stacks), SIGKILL; return
    once none runs."""
    found = processes(token)
    for proc in found:
        with contextlib.suppress(psutil.Error):
            proc.send_signal(first)
    if first != signal.SIGKILL:
        psutil.wait_procs(found, timeout=STACKS_GRACE_S)
        kill_all(token)
        return
    _, alive = psutil.wait_procs(found, timeout=STACKS_GRACE_S)
    if alive:
        raise RuntimeError(f"processes {[p.pid for p in alive]} outlived SIGKILL")


def tail(text: str | None) -> str:
    return (text or "")[-TAIL:]


def run(cmd: list, *, timeout: float, check: bool = False, env: dict | None = None,
        **kwargs) -> subprocess.CompletedProcess:
    """Run `cmd` to its end within `timeout` seconds, its output captured as text; fail the test on a timeout (and,
    with `check`, on a non-zero exit), naming the command and the output's tail."""
    name = os.path.basename(str(cmd[0]))
    env, token = _marked(env)
    with subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                          **kwargs) as proc:
        try:
            out, err = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            kill_all(token, signal.SIGABRT)
            out, err = proc.communicate()
            pytest.fail(f"{name} did not finish in {timeout:g} s; it and every process it started were killed. "
                        f"Their stacks and output:\n{tail(out)}\n{tail(err)}", pytrace=False)
        finally:
            kill_all(token)  # what it left behind
    if check and proc.returncode:
        pytest.fail(f"{name} exited with {proc.returncode}:\n{tail(out)}\n{tail(err)}", pytrace=False)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


@contextlib.contextmanager
def started(cmd: list, *, env: dict | None = None, **kwargs) -> Iterator[subprocess.Popen]:
    """`Popen(cmd)`; when the block is left, it and every process it started are killed if still running."""
    env, token = _marked(env)
    proc = subprocess.Popen(cmd, env=env, **kwargs)
    try:
        yield proc
    finally:
        kill_all(token)
        proc.wait()
