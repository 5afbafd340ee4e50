"""Wall time of the test suite in a fresh clone: what `bash .ci/run` costs on this machine.

    .venv/bin/python -m benchmarks.test_suite                 # clone HEAD to a temporary folder, set up, run the suite
    .venv/bin/python -m benchmarks.test_suite --runs 3        # three fresh clones in a row, one row each
    .venv/bin/python -m benchmarks.test_suite --cpu-hog 2     # the same while 2 busy processes hold the cores

Clones the committed HEAD (uncommitted changes are not measured), times `bash scripts/setup.sh` (the virtual
environment's set-up, from pip's cache) and then `bash scripts/test.sh` (the README's test command, which CI runs), and
records pytest's counts, its own wall time, the failed tests and the slowest tests (`--durations`), beside the
machine's fp32 matmul rate measured alone just before each run (this machine's speed varies from day to day) and the
load average before and after. `--cpu-hog N` starts N busy-looping processes at normal priority after the matmul
reference and before the clone, and stops them after the suite: the suite must stay green on a machine that other
work keeps busy (its timing is then not the suite's own). Runs under a hog are recorded in their own section.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import re
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

from benchmarks import schema
from benchmarks.provenance import ROOT
from benchmarks.training_speed import matmul_gflops

SLOWEST = 15
"""Slowest tests kept in the result."""
SUMMARY = re.compile(r"=+ (?P<counts>.*?) in (?P<seconds>[\d.]+)s")
DURATION = re.compile(r"^(?P<seconds>[\d.]+)s (?P<phase>call|setup|teardown) +(?P<test>\S+)", re.M)
FAILED = re.compile(r"^(?:FAILED|ERROR) (?P<test>\S+)", re.M)
HOG = "while True: pass"


def parse_pytest(output: str) -> dict:
    """pytest's final counts (passed, failed, ...), its wall seconds and its `--durations` rows."""
    match = list(SUMMARY.finditer(output))
    if not match:
        raise ValueError("no pytest summary line in the suite's output:\n" + output[-2000:])
    last = match[-1]
    counts = {word: int(n) for n, word in re.findall(r"(\d+) (\w+)", last["counts"])}
    slowest = [{"test": m["test"], "phase": m["phase"], "seconds": float(m["seconds"])}
               for m in DURATION.finditer(output)]
    return {"counts": counts, "pytest_seconds": float(last["seconds"]), "slowest": slowest[:SLOWEST],
            "failed_tests": sorted(set(FAILED.findall(output)))}


def timed(cmd: list[str], cwd: Path) -> tuple[float, str, int]:
    start = time.monotonic()
    done = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, check=False)
    return time.monotonic() - start, done.stdout + done.stderr, done.returncode


@contextlib.contextmanager
def cpu_hog(processes: int) -> Iterator[None]:
    """`processes` busy-looping Python processes at normal priority for the duration of the block."""
    hogs = [subprocess.Popen([sys.executable, "-c", HOG]) for _ in range(processes)]
    try:
        yield
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()


def fresh_clone_run(run: int, hog: int) -> tuple[dict, dict]:
    """One clone of HEAD set up and tested: its table row and its slowest and failed tests."""
    gflops = matmul_gflops()
    load_before = os.getloadavg()[0]
    with cpu_hog(hog), tempfile.TemporaryDirectory(prefix="hemidiff-suite-") as tmp:
        clone = Path(tmp) / "clone"
        subprocess.run(["git", "clone", "--quiet", str(ROOT), str(clone)], check=True)
        setup_s, setup_out, code = timed(["bash", "scripts/setup.sh"], clone)
        if code:
            raise SystemExit(f"scripts/setup.sh failed ({code}):\n{setup_out[-3000:]}")
        tests_s, out, code = timed(["bash", "scripts/test.sh", f"--durations={SLOWEST}"], clone)
    parsed = parse_pytest(out)
    row = {"run": run, "setup_s": round(setup_s, 1), "tests_s": round(tests_s, 1), "pytest_s": parsed["pytest_seconds"],
           "exit_code": code, "matmul_gflops": round(gflops, 1), "cpu_hog": hog,
           "load_before": round(load_before, 1), "load_after": round(os.getloadavg()[0], 1), **parsed["counts"]}
    return row, {"run": run, "failed": parsed["failed_tests"], "slowest": parsed["slowest"]}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=1, help="fresh clones tested one after the other (default 1)")
    parser.add_argument("--cpu-hog", type=int, default=0, metavar="N",
                        help="busy processes holding the cores during each run (default 0: the machine alone)")
    args, run = schema.start(parser, "test_suite", argv)
    rows, details = [], []
    for i in range(1, args.runs + 1):
        row, detail = fresh_clone_run(i, args.cpu_hog)
        rows.append(row)
        details.append(detail)
        print(f"run {i}: {row}", flush=True)
    hogged = args.cpu_hog > 0
    section = schema.section(
        "fresh_clone_under_hog" if hogged else "fresh_clone",
        f"The suite in a fresh clone while {args.cpu_hog} busy processes hold the cores" if hogged
        else "The suite in a fresh clone (`bash scripts/test.sh`)",
        [schema.column("run"), schema.column("passed"), schema.column("failed"), schema.column("skipped"),
         schema.column("setup_s", "set-up s (venv from pip's cache)"), schema.column("tests_s", "tests s"),
         schema.column("matmul_gflops", "fp32 matmul GFLOP/s (alone, just before)"),
         schema.column("load_before", "load before"), schema.column("load_after", "load after"),
         schema.column("exit_code", "exit")],
        rows, provenance=run.finish(), settings={"runs": args.runs, "cpu_hog": args.cpu_hog},
        extra={"runs": details},
        description="Wall seconds of the README's test command in clones of the committed HEAD, one after the other, "
        "set-up excluded (`tests s`), with the machine's matmul rate measured alone just before each run as the day's "
        "reference figure" + (f"; {args.cpu_hog} busy-looping processes at normal priority ran beside each run, so "
        "its times are not the suite's own." if hogged else "."),
    )
    schema.merge(args.results, "test_suite", "Test suite wall time", section)
    if any(row["exit_code"] for row in rows):
        raise SystemExit(f"the suite failed: {[d['failed'] for d in details]}")


if __name__ == "__main__":
    main()
