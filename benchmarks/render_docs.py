"""Fill the result tables and values of README.md, docs/*.md and benchmarks/README.md from benchmarks/results/.

    .venv/bin/python -m benchmarks.render_docs           # rewrite every generated block and value
    .venv/bin/python -m benchmarks.render_docs --check   # exit 1 and name the blocks that differ from the results

A generated block sits between two markers; everything between them is replaced:

    <!-- results:latency/inference -->                           a section's table, every column
    <!-- results:latency/inference columns=variant,DDIM-10_ms --> only these columns, in this order
    <!-- results:quickstart/runs last=3 -->                      only the last 3 rows
    <!-- results:quickstart/runs rows=10,10b -->                 only these rows (labelled as `@LABEL` below)
    <!-- results:index -->                                        benchmarks/README.md's list of suites
    <!-- /results -->

The table is `benchmarks.schema.table` of that section, the same rendering as the suite's report.md, followed by
one line naming its source. A generated value sits inline, in a sentence or a table cell:

    <!-- value:test_suite/fresh_clone {passed} tests in {tests_s:.0f} s -->703 tests in 509 s<!-- /value -->
    <!-- value:quickstart/runs@12 {success_count}/{episodes} -->17/20<!-- /value -->

The template is a `str.format` over one row of the section, as a column's `fmt`: its last row, or with `@LABEL` the
row whose first column reads LABEL or whose first word (up to a colon or a space) is LABEL (quickstart's
`12: run 11's settings ...`); a label with spaces in brackets, `@[HemiDiff (full)]`.
`tests/test_benchmark_docs.py` runs the check.
"""

from __future__ import annotations

import argparse
import ast
import re
import sys
from pathlib import Path

from benchmarks import provenance, schema
from benchmarks.provenance import ROOT

DOCUMENTS = ("README.md", "docs/*.md", "benchmarks/README.md")
SUITES = {suite: suite for suite in ("scripted_success", "aloha_scripted", "env_speed", "data_loading",
                                     "training_speed", "latency", "few_step_sampling", "coordination", "dino_features",
                                     "pointcloud_diagnosis", "expert_cost")} | {
    "quickstart": "quickstart_record", "reproduce/cpu": "reproduce"}
"""The suites on the shared schema, in index order: results folder (benchmarks/results/<suite>/) -> the module that
writes it (benchmarks/<module>.py or the package benchmarks/<module>/)."""
BLOCK = re.compile(r"(<!-- results:(?P<spec>[^>]*?) -->\n)(?P<body>.*?)(<!-- /results -->)", re.DOTALL)
VALUE_SPEC = re.compile(r"(?P<where>[^@\s]+)(?:@(?:\[(?P<spaced>[^\]]+)\]|(?P<label>\S+)))?\s+(?P<template>.+)")
VALUE = re.compile(r"(<!-- value:(?P<spec>[^>]*?) -->)(?P<body>[^<\n]*)(<!-- /value -->)")


def documents() -> list[Path]:
    return sorted({p for pattern in DOCUMENTS for p in ROOT.glob(pattern)})


def section_block(spec: str, results: Path) -> str:
    where, _, options = spec.partition(" ")
    suite, _, name = where.rpartition("/")
    columns, last, labels = None, None, None
    for option in options.split():
        key, _, value = option.partition("=")
        if key == "columns":
            columns = value.split(",")
        elif key == "last":
            last = int(value)
        elif key == "rows":
            labels = value.split(",")
        else:
            raise ValueError(f"results:{spec}: unknown option {key!r} (known: columns, last, rows)")
    sec = schema.get_section(schema.load(results / suite / "results.json"), name)
    if labels:
        sec = {**sec, "rows": [labelled(sec, label, spec) for label in labels]}
    if last:
        sec = {**sec, "rows": sec["rows"][-last:]}
    source, prov = f"benchmarks/results/{suite}/report.md", sec["provenance"]
    run = f"`{provenance.readable_command(prov['command'])}`" if prov.get("command") else "command not recorded"
    if prov.get("git_commit"):
        run += f" at commit {prov['git_commit']}"
    return schema.table(sec, columns) + f"\n\nFrom [{source}]({{root}}{source}) (`{name}`; {run}).\n"


def labelled(sec: dict, label: str, spec: str) -> dict:
    """The last row of `sec` whose first column reads `label`, or whose first word (up to a colon or a space) is
    `label`."""
    first = sec["columns"][0]["key"]
    rows = [r for r in sec["rows"] if label in (str(r.get(first)), re.split(r"[: ]", str(r.get(first)), maxsplit=1)[0])]
    if not rows:
        raise KeyError(f"{spec}: section {sec['name']!r} has no row {label!r} (first column {first!r})")
    return rows[-1]


def value(spec: str, results: Path) -> str:
    """The text of an inline value: `suite/section[@LABEL] template` rendered over that row (default: the last)."""
    match = VALUE_SPEC.fullmatch(spec)
    if not match:
        raise ValueError(f"value:{spec}: expected `suite/section[@LABEL or @[LABEL WITH SPACES]] template`")
    suite, _, name = match["where"].rpartition("/")
    label, template = match["label"] or match["spaced"], match["template"]
    sec = schema.get_section(schema.load(results / suite / "results.json"), name)
    row = labelled(sec, label, f"value:{spec}") if label else sec["rows"][-1]
    return schema.cell(row, {"fmt": template})


def docstring(module: str) -> str:
    """The docstring of `benchmarks/<module>.py`, or of `benchmarks/<module>/__main__.py` for a package."""
    path = ROOT / "benchmarks" / f"{module}.py"
    if not path.exists():
        path = ROOT / "benchmarks" / module / "__main__.py"
    return ast.get_docstring(ast.parse(path.read_text())) or ""


def documented_command(module: str) -> str:
    """The first `-m benchmarks.<module>` command of the module's docstring."""
    lines = [line.strip() for line in docstring(module).splitlines()]
    command = next((line for line in lines if f"-m benchmarks.{module}" in line), f"python -m benchmarks.{module}")
    return command.split("  #")[0].strip()


def cost(sec: dict) -> str:
    prov = sec["provenance"]
    if prov.get("wall_s") is None:
        return f"{sec['name']}: not recorded"
    how = f" ({prov['wall_s_from']})" if prov.get("wall_s_from") else ""
    return f"{sec['name']}: {prov['wall_s'] / 60:.1f} min{how}"


def index_block(results: Path) -> str:
    lines = ["| suite | command | measures | measured cost (wall time of the committed run) |", "|---|---|---|---|"]
    for suite, module in SUITES.items():
        res = schema.load(results / suite / "results.json")
        lines.append(f"| [{suite}]({{root}}benchmarks/results/{suite}/report.md) | `{documented_command(module)}` | "
                     f"{docstring(module).splitlines()[0]} | {'; '.join(cost(s) for s in res['sections'])} |")
    return "\n".join(lines) + "\n"


def render(text: str, document: Path, results: Path = schema.RESULTS) -> str:
    """`text` with every generated block rebuilt from `results`; links made relative to `document`."""
    root = "../" * (len(document.resolve().relative_to(ROOT).parts) - 1)

    def block(match: re.Match) -> str:
        spec = match["spec"].strip()
        body = index_block(results) if spec == "index" else section_block(spec, results)
        return match.group(1) + body.replace("{root}", root) + match.group(4)

    def inline(match: re.Match) -> str:
        return match.group(1) + value(match["spec"].strip(), results) + match.group(4)

    return VALUE.sub(inline, BLOCK.sub(block, text))


def stale(results: Path = schema.RESULTS) -> list[str]:
    """The documents whose generated blocks differ from what `results` renders."""
    return [str(doc.relative_to(ROOT)) for doc in documents()
            if render(doc.read_text(), doc, results) != doc.read_text()]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only report documents that differ; exit 1 if any")
    args = parser.parse_args(argv)
    if args.check:
        differ = stale()
        if differ:
            sys.exit("result tables differ from benchmarks/results/ in: " + ", ".join(differ)
                     + " (run python -m benchmarks.render_docs)")
        return
    for doc in documents():
        text = doc.read_text()
        new = render(text, doc)
        if new != text:
            doc.write_text(new)
            print(f"updated {doc.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
