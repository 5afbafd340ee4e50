#!/usr/bin/env bash
# Set up .venv if needed, then run the main job: scripted demos -> train a small HemiDiff -> evaluate.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export MUJOCO_GL="${MUJOCO_GL:-egl}" HF_HUB_OFFLINE=1 WANDB_MODE=disabled
exec .venv/bin/hemidiff-quickstart "$@"
