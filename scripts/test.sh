#!/usr/bin/env bash
# Set up .venv if needed, then run the whole test suite (CPU only, offline).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export MUJOCO_GL="${MUJOCO_GL:-egl}" HF_HUB_OFFLINE=1 WANDB_MODE=disabled
set +e
# Two workers (pytest-xdist), one per core; `-n 0` runs the suite in one process.
.venv/bin/python -m pytest -n 2 --dist worksteal "$@"
status=$?
set -e
if [ "$status" -eq 5 ]; then
  echo "pytest collected no tests" >&2
  exit 1
fi
exit "$status"
