"""`bounded.run` fails a hung child fast, with every descendant's stack, and leaves none of them running, even one
in a session of its own (as torchrun starts its ranks)."""

import subprocess
import sys
import time

import bounded
import psutil
import pytest

LEAVES_A_GRANDCHILD = """
import subprocess, sys
child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)"], start_new_session=True,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
print("grandchild", child.pid, flush=True)
"""
HANGS = LEAVES_A_GRANDCHILD + "import time; time.sleep(600)\n"


def gone(pid: int) -> bool:
    return not psutil.pid_exists(pid) or psutil.Process(pid).status() == psutil.STATUS_ZOMBIE


def test_a_hung_child_fails_fast_with_its_stacks_and_leaves_no_process_behind():
    start = time.monotonic()
    with pytest.raises(pytest.fail.Exception) as failure:
        bounded.run([sys.executable, "-c", HANGS], timeout=10)
    assert time.monotonic() - start < 10 + bounded.STACKS_GRACE_S + 5
    message = str(failure.value)
    assert "did not finish in 10 s" in message and "(most recent call first)" in message  # the child's stack
    assert gone(int(message.split("grandchild ")[1].split()[0]))


def test_a_finished_childs_leftovers_are_killed_and_its_output_kept():
    done = bounded.run([sys.executable, "-c", LEAVES_A_GRANDCHILD], timeout=60, check=True)
    assert done.returncode == 0 and gone(int(done.stdout.split()[1]))


def test_started_kills_what_is_left_when_the_block_ends():
    with bounded.started([sys.executable, "-c", HANGS], stdout=subprocess.PIPE, text=True) as proc:
        grandchild = int(proc.stdout.readline().split()[1])
    assert proc.returncode is not None and gone(grandchild)
