"""Benchmarks of HemiDiff and gym_bimanual (`python -m benchmarks.<suite>`; benchmarks/README.md lists them).

Shared core: `provenance` (what a run records about itself), `schema` (the result layout and its Markdown),
`runner` (running other programs), `rollout` (closed-loop episodes through LeRobot's evaluation loop),
`render_docs` (README and docs tables from the results).
"""
