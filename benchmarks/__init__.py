"""Benchmarks of HemiDiff and gym_bimanual (`python -m benchmarks.<suite>`; benchmarks/README.md lists them).

Shared core: `provenance` (what a run records about itself), `schema` (the result layout and its Markdown),
`runner` (running other programs),
`render_docs` (README and docs tables from the results).
"""

import os

# Headless rendering, no hub downloads, no wandb, unless the caller says otherwise: set on importing the package,
# i.e. before any benchmark module (`python -m benchmarks.<suite>`) imports mujoco, lerobot or the hub client.
for _name, _value in (("MUJOCO_GL", "egl"), ("HF_HUB_OFFLINE", "1"), ("WANDB_MODE", "disabled")):
    os.environ.setdefault(_name, _value)
