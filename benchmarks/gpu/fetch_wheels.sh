#!/usr/bin/env bash
# Download, into .whl/, the wheels the GPU machine needs to run the project: every package of this project's .venv
# that the GPU image (benchmarks/gpu/image_packages.txt, from the device tool's KINDS.md) lacks, at the version
# installed here, minus development-, teleoperation- and logging-only ones. Run on the CPU machine before
# benchmarks/gpu/run.sh; .whl/ is git-ignored and travels with the device call's `carry`.
set -euo pipefail
cd "$(dirname "$0")/../.."
SKIP='^(lerobot-policy-hemidiff|ruff|dynamixel-sdk|pyserial|mujoco-studio.*|wandb|sentry-sdk|gitpython|gitdb|smmap|torchcodec|truststore|robosuite-models|pettingzoo|glfw)$'
norm() { tr 'A-Z_' 'a-z-' | sort -u; }
missing=$(comm -23 <(.venv/bin/python -m pip list --format=freeze 2>/dev/null | cut -d= -f1 | norm) \
                   <(norm < benchmarks/gpu/image_packages.txt) | grep -Ev "$SKIP")
mkdir -p .whl
grep -qx '/.whl/' .git/info/exclude 2>/dev/null || echo '/.whl/' >> .git/info/exclude
for name in $missing; do
  version=$(.venv/bin/python -m pip show "$name" 2>/dev/null | sed -n 's/^Version: //p')
  ls .whl | grep -qi "^${name//-/[-_]}-${version}-" && continue
  .venv/bin/python -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
    --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_17_x86_64 \
    --platform manylinux2014_x86_64 --platform any -d .whl "$name==$version"
done
size=$(du -sm .whl | cut -f1)
echo "fetch_wheels: $(ls .whl | wc -l) wheels, ${size} MiB in .whl/"
if [ "$size" -gt 56 ]; then
  echo "fetch_wheels: .whl/ is over 56 MiB; the device call carries at most 64 MiB with the working tree" >&2
  exit 1
fi
