"""The result tables of README.md, docs/ and benchmarks/README.md are what benchmarks/results/ renders; every result
file is in the shared schema; benchmark code never writes to git."""

import json
import re
import shutil
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks import render_docs, schema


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
    assert "README.md" in render_docs.stale(results)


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
