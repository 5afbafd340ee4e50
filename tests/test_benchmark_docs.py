"""The result tables and values of README.md, docs/ and benchmarks/README.md are what benchmarks/results/ renders;
every other figure quoted beside a results or protocol file (or in a table whose introduction names one) is in
that file; every result file is in the shared schema; benchmark code never writes to git; the README fits a newcomer's
first read and docs/ prose fits 120 columns."""

import json
import re
import shlex
import shutil
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks import provenance, render_docs, schema


def test_documents_match_the_results():
    assert render_docs.stale() == [], "run `python -m benchmarks.render_docs` (or the results changed by hand)"


def test_every_shared_suite_has_a_generated_table_somewhere():
    text = "".join(doc.read_text() for doc in render_docs.documents())
    blocks = [m["spec"] for m in render_docs.BLOCK.finditer(text)]
    assert "index" in blocks
    for suite in render_docs.SUITES:
        assert any(spec.startswith(f"{suite}/") for spec in blocks), suite


def test_a_changed_result_makes_the_documents_stale(tmp_path):
    results = tmp_path / "results"
    shutil.copytree(schema.RESULTS, results)
    assert render_docs.stale(results) == []
    path = results / "scripted_success" / "results.json"
    res = json.loads(path.read_text())
    res["sections"][0]["rows"][0]["successes"] -= 1
    path.write_text(json.dumps(res))
    assert "docs/results.md" in render_docs.stale(results)


@pytest.mark.parametrize("suite", render_docs.SUITES)
def test_results_are_in_the_shared_schema_with_provenance(suite):
    res = schema.load(suite)
    assert res["suite"] == suite and res["sections"]
    for sec in res["sections"]:
        assert {"name", "title", "provenance", "columns", "rows", "settings", "notes"} <= set(sec)
        prov = sec["provenance"]
        assert prov.get("git_commit") or prov.get("migrated_from"), f"{suite}/{sec['name']}: no commit recorded"
        assert "command" in prov
        schema.table(sec)  # every column renders
    assert (schema.results_dir(suite) / "report.md").read_text() == schema.markdown(res)


GIT_WRITE = re.compile(r"[\"']git[\"']\s*,\s*[\"'](commit|add|push|tag|reset|checkout|stash|rm|mv)[\"']")


@pytest.mark.parametrize("script", sorted(p.relative_to(ROOT).as_posix() for p in (ROOT / "benchmarks").rglob("*.py")))
def test_benchmarks_never_write_to_git(script):
    assert not GIT_WRITE.search((ROOT / script).read_text())


def test_cells_render_missing_values_as_a_dash():
    col = schema.column("x", fmt="{x:.1f} ({y:.2f})")
    assert schema.cell({"x": 1.25, "y": 0.5}, col) == "1.2 (0.50)"
    assert schema.cell({"x": 1.25, "y": None}, col) == "-"
    assert schema.cell({"x": 1.25}, col) == "-"


def test_an_inline_value_and_a_row_selection_render_from_the_results():
    row = render_docs.labelled(schema.get_section(schema.load("quickstart"), "runs"), "12", "test")
    assert row["label"].startswith("12: ")
    assert render_docs.value("quickstart/runs@12 {success_count}/{episodes}", schema.RESULTS) == (
        f"{row['success_count']}/{row['episodes']}")
    assert render_docs.value("reproduce/cpu/success@[HemiDiff (full)] {t0:.0f}", schema.RESULTS) == "84"
    stale = "<!-- value:quickstart/runs@12 {success_count}/{episodes} -->18/20<!-- /value -->"
    assert render_docs.render(stale, render_docs.ROOT / "README.md") == stale.replace("18/20", "17/20")


def test_a_recorded_command_reads_without_nested_quotes():
    words = ["python", "-m", "benchmarks.quickstart_record", "--label", "run 12's checkpoint", "--x", '{"a": 1}']
    joined = provenance.shell_join(words)
    assert joined == """python -m benchmarks.quickstart_record --label "run 12's checkpoint" --x '{"a": 1}'"""
    assert shlex.split(joined) == words
    assert provenance.readable_command(shlex.join(words)) == joined
    assert provenance.readable_command("python x.py policy ... (6 invocations, the settings' commands)") == (
        "python x.py policy ... (6 invocations, the settings' commands)")  # not shell words: as recorded


CITED = re.compile(r"benchmarks/(?:results|protocols)/[\w./-]*")
"""A results or protocol file (or folder) that a paragraph names."""
NUMBER = re.compile(r"(?<![\w.\-/])(\d{1,3}(?:,\d{3})+|\d+)(?:\.(\d+))?(?!\w)")
SCALES = (1, 100, 1000, 1e-3, 1 / 60, 1 / 3600)
"""A figure may quote a file's value in other units: per cent of a fraction, ms of s, s of ms, minutes or hours of s."""
NOT_IN_A_FILE = {
    ("docs/aloha.md", "0.92"): "arithmetic: a 480x640 RGB frame is 921,600 bytes",
    ("docs/teleoperation.md", "25"): "arithmetic: 46x34 patches against 9x7",
    ("docs/performance.md", "2.15"): "a cProfile run by hand, which wrote no results file",
}
"""Figures quoted beside a results file that are not measured values of it, and why."""


def paragraphs(text: str) -> list[str]:
    """The paragraphs and list items of a Markdown document, generated blocks, values and code left out."""
    text = re.sub(r"<!-- results:.*?<!-- /results -->|<!-- value:.*?<!-- /value -->|```.*?```", "", text,
                  flags=re.DOTALL)
    return re.split(r"\n\s*\n|\n(?=- )", text)


def file_values(cited: str) -> set[float]:
    """Every number in the cited protocol file, or in the files of the cited results folder (for a results file, its
    folder: a suite's report, data and plots are one record)."""
    path = ROOT / cited.rstrip("/.")
    while not path.exists() or (path.is_file() and "results" in path.parts):
        path = path.parent
    files = [path] if path.is_file() else [f for f in path.rglob("*") if f.suffix in (".json", ".md")]
    text = " ".join(f.read_text() for f in files).replace(",", "")
    return {float(m) for m in re.findall(r"-?\d+(?:\.\d+)?(?:e-?\d+)?", text)}


def figures_not_in_their_files(text: str, document: str) -> list[str]:
    """Each figure of a paragraph that names results or protocol files, that none of those files holds (at the
    figure's precision, in one of `SCALES`). A table that names no file answers to the paragraph that introduces it."""
    missing, before = [], []
    for para in paragraphs(text):
        cited = CITED.findall(para)
        if not cited and para.lstrip().startswith("|"):
            cited = before
        before = cited
        if not cited:
            continue
        values = set().union(*(file_values(c) for c in cited))
        for m in NUMBER.finditer(para):
            digits = len(m[2] or "")
            figure = float(m[1].replace(",", "") + (f".{m[2]}" if m[2] else ""))
            if (document, m[0]) in NOT_IN_A_FILE:
                continue
            if not any(round(v * s, digits) == figure for v in values for s in SCALES):
                missing.append(f"{document}: {m[0]} (beside {sorted(set(cited))})")
    return missing


def test_every_figure_quoted_beside_a_results_file_is_in_that_file():
    missing = [f for doc in render_docs.documents()
               for f in figures_not_in_their_files(doc.read_text(), str(doc.relative_to(ROOT)))]
    assert missing == [], "quote the results file's figure, or render it (benchmarks.render_docs)"
    assert all(figure in (ROOT / doc).read_text() for doc, figure in NOT_IN_A_FILE)


def test_a_figure_that_disagrees_with_its_results_file_is_named():
    stale = "Two cameras at 96x128 cost 0.61 ms a sample against 10.9 ms (benchmarks/results/data_loading/)."
    assert figures_not_in_their_files(stale, "x.md") == [
        "x.md: 0.61 (beside ['benchmarks/results/data_loading/'])", "x.md: 10.9 (beside ['benchmarks/results/data_loading/'])"]
    assert figures_not_in_their_files(stale.replace("0.61", "0.56").replace("10.9", "11.2"), "x.md") == []


def test_a_table_is_checked_against_the_file_its_introduction_names():
    intro = "Frame-store reads ([data loading](../benchmarks/results/data_loading/report.md)):"
    table = "| cameras | ms |\n|---|---|\n| 2 at 96x128 | 0.61 |"
    assert figures_not_in_their_files(f"{intro}\n\n{table}", "x.md") == [
        "x.md: 0.61 (beside ['benchmarks/results/data_loading/report.md'])"]
    assert figures_not_in_their_files(f"{intro}\n\n{table.replace('0.61', '0.56')}", "x.md") == []
    assert figures_not_in_their_files(f"No file here.\n\n{table}", "x.md") == []


def test_the_readme_fits_a_first_read():
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= 200
    long = [n for n, line in enumerate(lines, 1) if len(line) > 120 and not line.startswith("|") and "](" not in line]
    assert long == [], f"README.md lines over 120 characters: {long}"


def test_docs_prose_fits_120_columns():
    """Prose lines of docs/ fit 120 columns; tables, code, generated blocks and values, links and a command quoted
    whole on its own line are left as they are."""
    long = []
    for doc in sorted((ROOT / "docs").glob("*.md")):
        text = re.sub(r"```.*?```|<!-- results:.*?<!-- /results -->", lambda m: "\n" * m[0].count("\n"),
                      doc.read_text(), flags=re.DOTALL)
        for n, line in enumerate(text.splitlines(), 1):
            words = line.strip()
            if len(line) > 120 and not words.startswith("|") and "](" not in line and "<!-- value:" not in line \
                    and not (words.startswith("`") and words.endswith("`")):
                long.append(f"docs/{doc.name}:{n}")
    assert long == [], f"docs/ prose lines over 120 characters: {long}"
