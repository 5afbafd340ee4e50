"""Training-sample cost of LeRobotDataset per recorded modality set: what bounds a CPU training step.

Run from the repository root:

    MUJOCO_GL=egl .venv/bin/python benchmarks/data_loading.py

For each configuration, ``hemidiff-demos`` records ``--episodes`` LiftTray episodes into a temporary dataset;
then ``LeRobotDataset`` with HemiDiff's default windows (2 observation steps, 16 actions) is indexed
``--samples`` times at spread-out frames, as lerobot-train's data loader does, and the median milliseconds per
sample are reported, with the time a batch of 64 takes in one loader process. LeRobot 0.6 decodes non-video
features row by row into Python lists (``hf_transform_to_torch``), and every delta-timestamp query decodes whole
rows, so array-valued features (point clouds, tactile pads) are paid for on every one of the ~20 rows a sample
touches. Writes ``benchmarks/results/data_loading.json`` and ``.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from lerobot_hemidiff.cli.quickstart import TABLE_FREE_BOX

RESULTS = Path(__file__).parent / "results"
BIN = Path(sys.executable).parent
CONFIGS = {
    "state only": ([], 512),
    "tactile": (["tactile"], 512),
    "pointcloud, 128 points": (["pointcloud"], 128),
    "pointcloud, 256 points": (["pointcloud"], 256),
    "pointcloud, 512 points": (["pointcloud"], 512),
    "pointcloud 256 + tactile": (["pointcloud", "tactile"], 256),
}
"""Name -> (modalities, points per cloud)."""
OBSERVATION_KEYS = {"pointcloud": "observation.pointcloud", "tactile": "observation.tactile"}


def record(root: Path, modalities: list[str], points: int, episodes: int) -> None:
    subprocess.run(
        [str(BIN / "hemidiff-demos"), "--task", "LiftTray-v0", "--episodes", str(episodes), "--root", str(root),
         "--num-points", str(points), "--workspace-box", *map(str, TABLE_FREE_BOX), "--modalities", *modalities],
        check=True, capture_output=True,
    )


def ms_per_sample(root: Path, modalities: list[str], samples: int) -> float:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    observation = ["observation.state", *(OBSERVATION_KEYS[m] for m in modalities)]
    delta = {key: [-0.1, 0.0] for key in observation} | {"action": [i / 10 for i in range(16)]}
    dataset = LeRobotDataset("local/data_loading", root=root, delta_timestamps=delta)
    dataset[0]  # warm-up
    times = []
    for i in range(samples):
        start = time.perf_counter()
        dataset[(i * 37) % len(dataset)]
        times.append(time.perf_counter() - start)
    return 1e3 * sorted(times)[len(times) // 2]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=5, help="episodes recorded per configuration")
    parser.add_argument("--samples", type=int, default=60, help="samples timed per configuration (median)")
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, (modalities, points) in CONFIGS.items():
            root = Path(tmp) / name.replace(" ", "_").replace(",", "").replace("+", "and")
            record(root, modalities, points, args.episodes)
            ms = ms_per_sample(root, modalities, args.samples)
            rows.append({"config": name, "modalities": modalities, "num_points": points, "ms_per_sample": ms,
                         "s_per_batch_64": 64 * ms / 1e3})
            print(json.dumps(rows[-1]), flush=True)
    result = {
        "command": "python benchmarks/data_loading.py " + " ".join(sys.argv[1:]),
        "machine": f"{platform.machine()}, {os.cpu_count()} CPU cores, no GPU",
        "load_average": os.getloadavg(),
        "rows": rows,
    }
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "data_loading.json").write_text(json.dumps(result, indent=2) + "\n")
    lines = [
        "# LeRobotDataset sample cost per recorded modality set", "",
        f"Command: `{result['command']}`; {result['machine']}; load average after {result['load_average']}.",
        (
            "One sample = 2 observation steps of the state and each modality + 16 actions (HemiDiff's default "
            "windows); median over spread-out frames; point clouds cropped above the table top."
        ),
        "",
        "| recorded | ms per sample | s per batch of 64 (one loader process) |", "|---|---|---|",
    ]
    lines += [f"| {r['config']} | {r['ms_per_sample']:.1f} | {r['s_per_batch_64']:.2f} |" for r in rows]
    (RESULTS / "data_loading.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
