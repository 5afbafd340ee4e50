"""The one result layout every benchmark writes, and its Markdown rendering.

A suite's results live in `benchmarks/results/<suite>/`: `results.json` (the data) and `report.md` (rendered from it,
never edited by hand). `results.json`:

    {"schema": SCHEMA, "suite": "env_speed", "title": "...", "description": "...",
     "sections": [                       # one per measured table; each ran as its own command
        {"name": "steps", "title": "...", "description": "...",
         "provenance": {...},            # provenance.Run.finish(): command, git commit, packages, CPU, load, wall_s
         "settings": {...},              # the run's parameters
         "columns": [{"key": "config", "label": "config", "fmt": "{config}"}, ...],
         "rows": [{...}, ...],           # measured values (and derived ones the table shows)
         "extra": {...},                 # measured values that are not rows (checks, ratios across rows)
         "notes": ["...", ...]}]}

A column's `fmt` is a `str.format` template over its row (`"{median_ms:.0f} ({ratio:.2f}x)"`); a field that is
missing or None renders as `-`. The same rendering fills the result tables of README.md and docs/ (see
`benchmarks.render_docs`), so a table in the documents is what the results file says.
"""

from __future__ import annotations

import argparse
import json
import string
import sys
from pathlib import Path

from benchmarks import provenance
from benchmarks.provenance import ROOT

SCHEMA = "hemidiff-benchmark-result/1"
RESULTS = ROOT / "benchmarks" / "results"


def column(key: str, label: str | None = None, fmt: str | None = None) -> dict:
    """A table column: `label` (default `key`) over the row's `fmt` (default the bare value of `key`)."""
    return {"key": key, "label": label or key, "fmt": fmt or "{" + key + "}"}


def section(name: str, title: str, columns: list[dict], rows: list[dict], *, provenance: dict,
            description: str = "", settings: dict | None = None, notes: list[str] | tuple = (),
            extra: dict | None = None) -> dict:
    keys = {c["key"] for c in columns}
    if len(keys) != len(columns):
        raise ValueError(f"section {name!r}: column keys repeat: {[c['key'] for c in columns]}")
    return {"name": name, "title": title, "description": description, "provenance": provenance,
            "settings": settings or {}, "columns": columns, "rows": rows, "extra": extra or {}, "notes": list(notes)}


def result(suite: str, title: str, sections: list[dict], description: str = "") -> dict:
    return {"schema": SCHEMA, "suite": suite, "title": title, "description": description, "sections": sections}


# ---------------------------------------------------------------- rendering
class _Cell(string.Formatter):
    def get_value(self, key, args, kwargs):
        value = kwargs[key]
        if value is None:
            raise KeyError(key)
        return value


def cell(row: dict, col: dict) -> str:
    try:
        text = _Cell().format(col["fmt"], **row)
    except (KeyError, TypeError, ValueError, IndexError):
        return "-"
    return text.replace("|", "\\|").replace("\n", " ")


def table(sec: dict, keys: list[str] | None = None) -> str:
    """The section's rows as a Markdown table (only the columns `keys`, in that order, when given)."""
    by_key = {c["key"]: c for c in sec["columns"]}
    unknown = [k for k in keys or [] if k not in by_key]
    if unknown:
        raise KeyError(f"section {sec['name']!r} has no columns {unknown}; it has {list(by_key)}")
    cols = [by_key[k] for k in keys] if keys else sec["columns"]
    lines = ["| " + " | ".join(c["label"] for c in cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(cell(row, c) for c in cols) + " |" for row in sec["rows"]]
    return "\n".join(lines)


def provenance_line(prov: dict) -> str:
    """One sentence: command, commit, CPU, load, duration (whatever the record holds)."""
    parts = [f"Command: `{provenance.readable_command(prov['command'])}`" if prov.get("command")
             else "Command: not recorded"]
    if prov.get("git_commit"):
        parts[0] += f" at commit {prov['git_commit']}" + (" with uncommitted changes" if prov.get("git_dirty") else "")
    if prov.get("cpu"):
        parts.append(f"{prov['cpu']['cores']}-core {prov['cpu']['arch']} CPU ({prov['cpu']['model']})")
    elif prov.get("machine"):
        parts.append(prov["machine"])
    before, after = prov.get("load_average_before"), prov.get("load_average_after")
    if before or after:
        parts.append("load average " + ", ".join(
            f"{v[0]:.1f} {when}" for v, when in ((before, "before"), (after, "after")) if v))
    if prov.get("wall_s") is not None:
        parts.append(f"{prov['wall_s']:.0f} s" + (f" ({prov['wall_s_from']})" if prov.get("wall_s_from") else ""))
    packages = {k: v for k, v in (prov.get("packages") or {}).items() if v}
    if packages:
        parts.append(", ".join(f"{k} {v}" for k, v in packages.items()))
    line = "; ".join(parts) + "."
    if prov.get("migrated_from"):
        line += f" Migrated from `{prov['migrated_from']}` (same numbers, new layout)."
    return line


def section_markdown(sec: dict) -> str:
    lines = [f"## {sec['title']}", ""]
    if sec.get("description"):
        lines += [sec["description"], ""]
    lines += [provenance_line(sec["provenance"]), ""]
    if sec.get("settings"):
        lines += [f"Settings: `{json.dumps(sec['settings'])}`.", ""]
    lines += [table(sec), ""]
    lines += [f"- {note}" for note in sec.get("notes", [])]
    return "\n".join(lines).rstrip() + "\n"


def markdown(res: dict) -> str:
    head = [f"# {res['title']}", "", "Generated from `results.json` by `benchmarks.schema`; do not edit.", ""]
    if res.get("description"):
        head += [res["description"], ""]
    body = "\n".join(section_markdown(s) for s in res["sections"])
    return "\n".join(head) + "\n" + body


# ---------------------------------------------------------------- files
def results_dir(suite: str) -> Path:
    return RESULTS / suite


def load(where: str | Path) -> dict:
    """A suite's result, by suite name or by its folder / results.json path."""
    path = Path(where)
    if not path.suffix:
        path = (path if path.is_dir() else results_dir(str(where))) / "results.json"
    res = json.loads(path.read_text())
    if res.get("schema") != SCHEMA:
        raise ValueError(f"{path}: schema {res.get('schema')!r}, expected {SCHEMA!r}")
    return res


def get_section(res: dict, name: str) -> dict:
    for sec in res["sections"]:
        if sec["name"] == name:
            return sec
    raise KeyError(f"{res['suite']} has no section {name!r}; it has {[s['name'] for s in res['sections']]}")


def write(res: dict, directory: Path) -> Path:
    """`directory`/results.json and report.md; prints the report."""
    directory.mkdir(parents=True, exist_ok=True)
    (directory / "results.json").write_text(json.dumps(res, indent=1) + "\n")
    report = markdown(res)
    (directory / "report.md").write_text(report)
    print(report)
    return directory


def merge(directory: Path, suite: str, title: str, *sections: dict, description: str = "") -> dict:
    """Add `sections` to the suite's result in `directory`, each replacing the section of its name; write both
    files."""
    existing = directory / "results.json"
    res = load(existing) if existing.exists() else result(suite, title, [], description)
    for sec in sections:
        names = [s["name"] for s in res["sections"]]
        if sec["name"] in names:
            res["sections"][names.index(sec["name"])] = sec
        else:
            res["sections"].append(sec)
    res["title"], res["description"] = title, description or res.get("description", "")
    write(res, directory)
    return res


def add_results_argument(parser: argparse.ArgumentParser, suite: str) -> None:
    parser.add_argument("--results", type=Path, default=results_dir(suite),
                        help=f"folder for results.json and report.md (default: benchmarks/results/{suite}; "
                        "point test or trial runs elsewhere)")


def start(parser: argparse.ArgumentParser, suite: str, argv: list[str] | None = None, module: str | None = None
          ) -> tuple[argparse.Namespace, provenance.Run]:
    """Add `--results`, parse `argv` (default: the command line) and start the run's provenance record (`module`:
    the script's name where it differs from the suite's)."""
    add_results_argument(parser, suite)
    argv = sys.argv[1:] if argv is None else argv
    return parser.parse_args(argv), provenance.start(suite, argv, module)
