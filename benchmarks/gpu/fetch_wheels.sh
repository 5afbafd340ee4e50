#!/usr/bin/env bash
# Download, into .whl/, the wheels the GPU machine needs to run the project: every package of this project's .venv
# that the GPU image (benchmarks/gpu/image_packages.txt, from the device tool's KINDS.md) lacks, at the version
# installed here, minus development-, teleoperation- and logging-only ones; gymnasium-robotics without its own
# tasks' model files (gym_bimanual uses only its utils). A device call carries at most 64 MiB, so the wheels are
# split into parts of at most 48 MiB, .whl/1, .whl/2, ...: one call per part, each carrying it (benchmarks/gpu/run.sh).
# Run on the CPU machine; .whl/ is git-ignored.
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
  find .whl -name "*.whl" | grep -qi "/${name//-/[-_]}-${version}-" && continue
  .venv/bin/python -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
    --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_17_x86_64 \
    --platform manylinux2014_x86_64 --platform any -d .whl "$name==$version"
done
.venv/bin/python - <<'PY'
import pathlib, shutil, zipfile

whl = pathlib.Path(".whl")
for wheel in whl.glob("gymnasium_robotics-*.whl"):  # drop the model files of gymnasium-robotics' own tasks
    slim = wheel.with_suffix(".slim")
    with zipfile.ZipFile(wheel) as zin, zipfile.ZipFile(slim, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            if not item.filename.startswith("gymnasium_robotics/envs/assets/"):
                zout.writestr(item, zin.read(item.filename))
    slim.replace(wheel)
limit, parts = 48 * 2**20, []
for wheel in sorted(whl.rglob("*.whl"), key=lambda w: -w.stat().st_size):
    part = next((p for p in parts if p[0] + wheel.stat().st_size <= limit), None)
    if part is None:
        part = [0, []]
        parts.append(part)
    part[0] += wheel.stat().st_size
    part[1].append(wheel)
for i, (size, wheels) in enumerate(parts, 1):
    (whl / str(i)).mkdir(exist_ok=True)
    for wheel in wheels:
        if wheel.parent != whl / str(i):
            shutil.move(wheel, whl / str(i) / wheel.name)
    print(f"fetch_wheels: .whl/{i}: {len(wheels)} wheels, {size / 2**20:.1f} MiB")
PY
