"""Every committed benchmark result says which code made it: its recorded commit is in this repository's history, the
tree was clean and the commit holds the benchmark module its command ran; or the record says why not in
`provenance_note`. The reproduce runner's Markdown reports are the renders of their JSON files."""

import json
import sys
from pathlib import Path

import bounded
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.reproduce import budget, parity, report
from benchmarks.schema import RESULTS, SCHEMA

NOTE = "provenance_note"
"""The record's own account of what about its provenance cannot be checked (unknown commit, uncommitted changes)."""


def git(*args: str) -> str | None:
    """Output of a read-only git command in the repository; None when it fails."""
    done = bounded.run(["git", *args], cwd=ROOT, timeout=60)
    return done.stdout.strip() if done.returncode == 0 else None


def records() -> list[tuple[Path, str, dict]]:
    """(file, name, provenance) of every result under benchmarks/results: each section's record of a shared-schema
    results.json, the top-level record of the reproduce runner's files (ledger, calibration, budget, parity)."""
    found = []
    for path in sorted(RESULTS.rglob("*.json")):
        data = json.loads(path.read_text())
        name = path.relative_to(RESULTS).as_posix()
        if data.get("schema") == SCHEMA:
            found += [(path, f"{name}:{sec['name']}", sec["provenance"]) for sec in data["sections"]]
        else:
            found.append((path, name, data.get("provenance")))
    return found


def benchmark_module(command: str) -> str | None:
    """The module a recorded command runs: `benchmarks/x` for `python -m benchmarks.x`, the path for
    `python benchmarks/x.py`; None when it names neither."""
    words = command.split()
    for before, word in zip(["", *words], words, strict=False):
        if before == "-m" and word.startswith("benchmarks."):
            return word.replace(".", "/")
        if word.startswith("benchmarks/") and word.endswith(".py"):
            return word
    return None


def unverifiable(prov: dict) -> list[str]:
    """What of the record cannot be checked against this repository's history; empty when it names a commit of the
    history, a clean tree and a commit that holds the benchmark its command ran."""
    commit = prov.get("git_commit")
    if not commit:
        return ["no git_commit recorded"]
    if git("cat-file", "-e", f"{commit}^{{commit}}") is None:
        return [f"commit {commit} is not in this repository's history"]
    gaps = []
    if prov.get("git_dirty") is not False:
        gaps.append("the tree had uncommitted changes" if prov.get("git_dirty") else "git_dirty not recorded")
    module = benchmark_module(prov.get("command") or "")
    candidates = [module] if module and module.endswith(".py") else [f"{module}.py", f"{module}/__main__.py"]
    if module is None:
        gaps.append(f"the command {prov.get('command')!r} names no benchmarks module")
    elif all(git("cat-file", "-e", f"{commit}:{path}") is None for path in candidates):
        gaps.append(f"commit {commit} has no {' or '.join(candidates)}")
    return gaps


@pytest.fixture(scope="module")
def history() -> None:
    """Skip unless the repository is a git checkout with its whole history (a shallow clone lacks old commits)."""
    if git("rev-parse", "--is-inside-work-tree") != "true":
        pytest.skip("not a git checkout: the recorded commits cannot be looked up")
    if git("rev-parse", "--is-shallow-repository") != "false":
        pytest.skip("shallow clone: a recorded commit may be missing only from this clone")


@pytest.mark.parametrize(("path", "name", "prov"), records(), ids=[name for _, name, _ in records()])
def test_a_result_names_clean_committed_code_or_says_why_not(history, path, name, prov):
    if git("ls-files", "--error-unmatch", str(path)) is None:
        pytest.skip(f"{name} is not committed (a run in progress)")
    assert isinstance(prov, dict), f"{name}: no provenance record"
    gaps = unverifiable(prov)
    if gaps:
        assert prov.get(NOTE), f"{name}: {'; '.join(gaps)}; rerun from a clean commit or explain it in `{NOTE}`"
    else:
        assert NOTE not in prov, f"{name}: the record checks out; its `{NOTE}` is stale"


def test_the_check_finds_each_gap(history):
    head = git("rev-parse", "--short", "HEAD")
    clean = {"git_commit": head, "git_dirty": False, "command": "python -m benchmarks.env_speed --steps 3"}
    assert unverifiable(clean) == []
    assert unverifiable({**clean, "command": "MUJOCO_GL=egl .venv/bin/python benchmarks/env_speed.py"}) == []
    assert unverifiable({**clean, "command": "python -m benchmarks.reproduce --micro"}) == []  # a package
    assert unverifiable({**clean, "git_commit": None}) == ["no git_commit recorded"]
    assert unverifiable({**clean, "git_commit": "0000000"}) == ["commit 0000000 is not in this repository's history"]
    assert unverifiable({**clean, "git_dirty": True}) == ["the tree had uncommitted changes"]
    assert unverifiable({**clean, "git_dirty": None}) == ["git_dirty not recorded"]
    assert unverifiable({**clean, "command": "python -m benchmarks.gone"}) == [
        f"commit {head} has no benchmarks/gone.py or benchmarks/gone/__main__.py"]
    assert unverifiable({**clean, "command": "make bench"}) == ["the command 'make bench' names no benchmarks module"]


RENDERS = [("claims.md", "ledger.json", report.markdown), ("calibration.md", "calibration.json",
           report.calibration_markdown), ("budget.md", "budget.json", budget.markdown),
           ("parity.md", "parity.json", parity.markdown)]
"""Each reproduce report and the JSON file (and function) it is rendered from."""


@pytest.mark.parametrize(("protocol", "render"), [(d, r) for d in sorted((RESULTS / "reproduce").iterdir()) for r in
                                                  RENDERS], ids=lambda x: x.name if isinstance(x, Path) else x[0])
def test_a_reproduce_report_is_the_render_of_its_json(protocol, render):
    markdown, source, function = render
    if not (protocol / source).exists():
        pytest.skip(f"{protocol.name} has no {source} (yet)")
    assert (protocol / markdown).read_text() == function(json.loads((protocol / source).read_text())), (
        f"{protocol / markdown} differs from the render of {source}: regenerate it with the runner's --report-only")
