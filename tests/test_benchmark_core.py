"""The benchmarks' shared core: provenance records, the result schema's merge, the subprocess runner's failure
report, the rollout's one-record-per-chunk hook."""

import sys
from pathlib import Path

import bounded
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks import provenance, runner, schema
from lerobot_hemidiff.workflows import rollout


def test_provenance_records_the_checkout_packages_cpu_and_load():
    record = provenance.start("env_speed", ["--steps", "3"]).finish(extra_field=1)
    head, status = (bounded.run(["git", *args], cwd=ROOT, timeout=60)
                    for args in (["rev-parse", "--short", "HEAD"], ["status", "--porcelain", "--untracked-files=no"]))
    if head.returncode:  # outside a git checkout: recorded as unknown
        assert record["git_commit"] == "" and record["git_dirty"] is None
    else:
        assert record["git_commit"] == head.stdout.strip() and record["git_dirty"] is bool(status.stdout.strip())
    assert record["command"] == "python -m benchmarks.env_speed --steps 3"
    assert record["packages"]["torch"] and record["packages"]["lerobot"]
    assert record["cpu"]["cores"] >= 1 and len(record["load_average_before"]) == 3
    assert record["wall_s"] >= 0 and record["extra_field"] == 1


def test_merge_replaces_the_section_of_the_same_name_and_keeps_the_others(tmp_path):
    prov = provenance.start("x", []).finish()

    def sec(name, value):
        return schema.section(name, name.title(), [schema.column("v")], [{"v": value}], provenance=prov)

    schema.merge(tmp_path, "x", "X", sec("a", 1), sec("b", 2))
    res = schema.merge(tmp_path, "x", "X", sec("a", 3))
    assert [(s["name"], s["rows"][0]["v"]) for s in res["sections"]] == [("a", 3), ("b", 2)]
    assert schema.load(tmp_path) == res
    assert (tmp_path / "report.md").read_text() == schema.markdown(res)


def test_runner_streams_lines_and_reports_a_failure_with_the_output_tail(tmp_path):
    seen = []
    done = runner.run([sys.executable, "-c", "print('a'); print('b')"], log=tmp_path / "ok.log",
                      on_line=lambda line, t: seen.append(line.strip()))
    assert seen == ["a", "b"] and (tmp_path / "ok.log").read_text() == "a\nb\n" and done.seconds >= 0
    with pytest.raises(runner.CommandFailed, match=r"exit 3(.|\n)*last words"):
        runner.run([sys.executable, "-c", "print('last words'); raise SystemExit(3)"])


def test_chunk_recorder_keeps_one_record_per_new_last_info():
    class Policy:
        last_info = None

    policy, seen = Policy(), []
    recorder = rollout.ChunkRecorder(on_chunk=lambda p, info: seen.append(info["chunk_seconds"]))
    for step in range(6):
        if step % 3 == 0:  # a new chunk every 3 actions
            policy.last_info = {"chunk_seconds": step}
        recorder(policy)
    assert [c["chunk_seconds"] for c in recorder.chunks] == seen == [0, 3]
