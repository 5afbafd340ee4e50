"""Wall time of the test suite in a fresh clone: what `bash .ci/run` costs on this machine.

    .venv/bin/python -m benchmarks.test_suite            # clone HEAD to a temporary folder, set up, run the suite

Clones the committed HEAD (uncommitted changes are not measured), times `bash scripts/setup.sh` (the virtual
environment's set-up, from pip's cache) and then `bash scripts/test.sh` (the README's test command, which CI runs), and
records pytest's counts, its own wall time and the slowest tests (`--durations`), beside the machine's fp32 matmul rate
measured in the same run (this machine's speed varies from day to day) and the load average before and after.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import tempfile
import time
from pathlib import Path

from benchmarks import schema
from benchmarks.provenance import ROOT
from benchmarks.training_speed import matmul_gflops

SLOWEST = 15
"""Slowest tests kept in the result."""
SUMMARY = re.compile(r"=+ (?P<counts>.*?) in (?P<seconds>[\d.]+)s")
DURATION = re.compile(r"^(?P<seconds>[\d.]+)s (?P<phase>call|setup|teardown) +(?P<test>\S+)", re.M)


def parse_pytest(output: str) -> dict:
    """pytest's final counts (passed, failed, ...), its wall seconds and its `--durations` rows."""
    match = list(SUMMARY.finditer(output))
    if not match:
        raise ValueError("no pytest summary line in the suite's output:\n" + output[-2000:])
    last = match[-1]
    counts = {word: int(n) for n, word in re.findall(r"(\d+) (\w+)", last["counts"])}
    slowest = [{"test": m["test"], "phase": m["phase"], "seconds": float(m["seconds"])}
               for m in DURATION.finditer(output)]
    return {"counts": counts, "pytest_seconds": float(last["seconds"]), "slowest": slowest[:SLOWEST]}


def timed(cmd: list[str], cwd: Path) -> tuple[float, str, int]:
    start = time.monotonic()
    done = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, check=False)
    return time.monotonic() - start, done.stdout + done.stderr, done.returncode


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    args, run = schema.start(parser, "test_suite", argv)
    gflops = matmul_gflops()
    with tempfile.TemporaryDirectory(prefix="hemidiff-suite-") as tmp:
        clone = Path(tmp) / "clone"
        subprocess.run(["git", "clone", "--quiet", str(ROOT), str(clone)], check=True)
        setup_s, setup_out, code = timed(["bash", "scripts/setup.sh"], clone)
        if code:
            raise SystemExit(f"scripts/setup.sh failed ({code}):\n{setup_out[-3000:]}")
        tests_s, out, code = timed(["bash", "scripts/test.sh", f"--durations={SLOWEST}"], clone)
    parsed = parse_pytest(out)
    row = {"setup_s": round(setup_s, 1), "tests_s": round(tests_s, 1), "pytest_s": parsed["pytest_seconds"],
           "exit_code": code, "matmul_gflops": round(gflops, 1), **parsed["counts"]}
    section = schema.section(
        "fresh_clone", "The suite in a fresh clone (`bash scripts/test.sh`)",
        [schema.column("passed"), schema.column("failed"), schema.column("skipped"),
         schema.column("setup_s", "set-up s (venv from pip's cache)"), schema.column("tests_s", "tests s"),
         schema.column("matmul_gflops", "fp32 matmul GFLOP/s (same run)"), schema.column("exit_code", "exit")],
        [row], provenance=run.finish(), extra={"slowest": parsed["slowest"]},
        description="Wall seconds of the README's test command in a clone of the committed HEAD, set-up excluded "
        "(`tests s`), with the machine's matmul rate measured just before as the day's reference figure.",
    )
    schema.merge(args.results, "test_suite", "Test suite wall time", section)


if __name__ == "__main__":
    main()
