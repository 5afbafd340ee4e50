"""Training-sample cost of LeRobotDataset per recorded modality set, LeRobot's reader vs this project's fast reader.

Run from the repository root:

    MUJOCO_GL=egl .venv/bin/python benchmarks/data_loading.py

For each configuration, ``hemidiff-demos`` records ``--episodes`` LiftTray episodes into a temporary dataset;
then ``LeRobotDataset`` with HemiDiff's default windows (2 observation steps, 16 actions) is indexed
``--samples`` times at spread-out frames, as lerobot-train's data loader does, once with LeRobot's own reader
(``HEMIDIFF_FAST_DATASET`` off) and once with ``lerobot_hemidiff.dataset_reader``, and the median milliseconds per
sample are reported, with the time a batch of 64 takes in one loader process. LeRobot 0.6 decodes non-video
features row by row into Python lists (``hf_transform_to_torch``), and every delta-timestamp query decodes whole
rows, so array-valued features (point clouds, tactile pads) are paid for on every one of the ~20 rows a sample
touches; the fast reader indexes in-memory columns. Writes ``benchmarks/results/data_loading.json`` and ``.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from provenance import MACHINE, git_commit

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
    "one 96x128 camera + pointcloud 128 + tactile": (["rgb", "pointcloud", "tactile"], 128),
}
"""Name -> (modalities, points per cloud)."""
OBSERVATION_KEYS = {"pointcloud": "observation.pointcloud", "tactile": "observation.tactile",
                    "rgb": "observation.images.top"}


def record(root: Path, modalities: list[str], points: int, episodes: int) -> None:
    subprocess.run(
        [str(BIN / "hemidiff-demos"), "--task", "LiftTray-v0", "--episodes", str(episodes), "--root", str(root),
         "--num-points", str(points), "--workspace-box", *map(str, TABLE_FREE_BOX), "--cameras", "top",
         "--modalities", *modalities],
        check=True, capture_output=True,
    )


def ms_per_sample(root: Path, modalities: list[str], samples: int, fast: bool) -> float:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_hemidiff import dataset_reader

    dataset_reader.install() if fast else dataset_reader.uninstall()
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
            stock, fast = (ms_per_sample(root, modalities, args.samples, use_fast) for use_fast in (False, True))
            rows.append({"config": name, "modalities": modalities, "num_points": points, "ms_per_sample": stock,
                         "s_per_batch_64": 64 * stock / 1e3, "fast_ms_per_sample": fast,
                         "fast_s_per_batch_64": 64 * fast / 1e3})
            print(json.dumps(rows[-1]), flush=True)
    commit = git_commit()
    result = {
        "command": "python benchmarks/data_loading.py " + " ".join(sys.argv[1:]),
        "git_commit": commit,
        "machine": MACHINE,
        "load_average": os.getloadavg(),
        "rows": rows,
    }
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "data_loading.json").write_text(json.dumps(result, indent=2) + "\n")
    lines = [
        "# LeRobotDataset sample cost per recorded modality set", "",
        f"Command: `{result['command']}` at commit {result['git_commit']}; {result['machine']}; load average after "
        f"{tuple(round(v, 1) for v in result['load_average'])}.",
        (
            "One sample = 2 observation steps of the state and each modality + 16 actions (HemiDiff's default "
            "windows); median over spread-out frames; point clouds cropped above the table top."
        ),
        "",
        "| recorded | LeRobot's reader: ms per sample | s per batch of 64 | fast reader: ms per sample | s per batch "
        "of 64 | speed-up |", "|---|---|---|---|---|---|",
    ]
    lines += [f"| {r['config']} | {r['ms_per_sample']:.1f} | {r['s_per_batch_64']:.2f} | "
              f"{r['fast_ms_per_sample']:.2f} | {r['fast_s_per_batch_64']:.3f} | "
              f"{r['ms_per_sample'] / r['fast_ms_per_sample']:.0f}x |" for r in rows]
    (RESULTS / "data_loading.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
