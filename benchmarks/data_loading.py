"""Training-sample cost of LeRobotDataset per recorded modality set, LeRobot's reader vs this project's fast reader.

Run from the repository root:

    MUJOCO_GL=egl .venv/bin/python -m benchmarks.data_loading --episodes 4 --samples 40
    MUJOCO_GL=egl .venv/bin/python -m benchmarks.data_loading --episodes 1 --samples 5 --only state --results /tmp/d

For each configuration, ``hemidiff-demos`` records ``--episodes`` LiftTray episodes into a temporary dataset;
then ``LeRobotDataset`` with HemiDiff's default windows (2 observation steps, 16 actions) is indexed
``--samples`` times at spread-out frames, as lerobot-train's data loader does, once with LeRobot's own reader
(``HEMIDIFF_FAST_DATASET`` off) and once with ``lerobot_hemidiff.dataset_reader``, and the median milliseconds per
sample are reported, with the time a batch of 64 takes in one loader process. LeRobot 0.6 decodes non-video
features row by row into Python lists (``hf_transform_to_torch``), and every delta-timestamp query decodes whole
rows, so array-valued features (point clouds, tactile pads) are paid for on every one of the ~20 rows a sample
touches; the fast reader indexes in-memory columns. Writes ``benchmarks/results/data_loading/`` (``results.json``,
``report.md``).
"""

from __future__ import annotations

import argparse
import json
import re
import tempfile
import time
from pathlib import Path

from lerobot.utils.constants import ACTION, OBS_STATE

from benchmarks import runner, schema
from lerobot_hemidiff.modalities import modality_keys
from lerobot_hemidiff.workflows.main_job import MainJob, MainJobOptions

MAIN_JOB = MainJob(MainJobOptions())
"""The main job's settings (the packaged train.json and eval.json): its point-cloud crop, if any."""
SUITE = "data_loading"
TITLE = "LeRobotDataset sample cost per recorded modality set"
COLUMNS = [
    schema.column("config", "recorded"),
    schema.column("ms_per_sample", "LeRobot's reader: ms per sample", "{ms_per_sample:.1f}"),
    schema.column("s_per_batch_64", "s per batch of 64", "{s_per_batch_64:.2f}"),
    schema.column("fast_ms_per_sample", "fast reader: ms per sample", "{fast_ms_per_sample:.2f}"),
    schema.column("fast_s_per_batch_64", "s per batch of 64 (fast)", "{fast_s_per_batch_64:.3f}"),
    schema.column("speed_up", "speed-up", "{speed_up:.0f}x"),
]
CONFIGS = {
    "state only": ([], 512),
    "tactile": (["tactile"], 512),
    "pointcloud, 128 points": (["pointcloud"], 128),
    "pointcloud, 256 points": (["pointcloud"], 256),
    "pointcloud, 512 points": (["pointcloud"], 512),
    "pointcloud, 2048 points": (["pointcloud"], 2048),
    "pointcloud 256 + tactile": (["pointcloud", "tactile"], 256),
    "one 96x128 camera + pointcloud 128 + tactile": (["rgb", "pointcloud", "tactile"], 128),
}
"""Name -> (modalities, points per cloud)."""
DESCRIPTION = ("One sample = 2 observation steps of the state and each modality + 16 actions (HemiDiff's default "
               "windows); median over spread-out frames; point clouds cropped as in the main job. 2048 points: a "
               "dense cloud, as a DP3-style expert reads before its own crop and farthest-point sampling inside the "
               "policy (whose cost per training step is in training_speed).")


def record(root: Path, modalities: list[str], points: int, episodes: int) -> None:
    runner.run([runner.BIN / "hemidiff-demos", "--task", "LiftTray-v0", "--episodes", episodes, "--root", root,
                "--num-points", points, *MAIN_JOB.crop_flags(),
                "--cameras", "top",
                "--modalities", *modalities])


def ms_per_sample(root: Path, modalities: list[str], samples: int, fast: bool) -> float:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata
    from lerobot.utils.feature_utils import dataset_to_policy_features

    from lerobot_hemidiff import dataset_reader

    dataset_reader.install() if fast else dataset_reader.uninstall()
    features = dataset_to_policy_features(LeRobotDatasetMetadata("local/data_loading", root=root).features)
    observation = [OBS_STATE, *(key for m in modalities for key in modality_keys(m, features))]
    delta = {key: [-0.1, 0.0] for key in observation} | {ACTION: [i / 10 for i in range(16)]}
    dataset = LeRobotDataset("local/data_loading", root=root, delta_timestamps=delta)
    dataset[0]  # warm-up
    times = []
    for i in range(samples):
        start = time.perf_counter()
        dataset[(i * 37) % len(dataset)]
        times.append(time.perf_counter() - start)
    return 1e3 * sorted(times)[len(times) // 2]


def section(rows: list[dict], prov: dict, settings: dict) -> dict:
    for row in rows:
        row["speed_up"] = row["ms_per_sample"] / row["fast_ms_per_sample"]
    return schema.section(
        "samples", "Milliseconds per training sample, LeRobot's reader vs the fast reader", COLUMNS, rows,
        provenance=prov, settings=settings, description=DESCRIPTION)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=5, help="episodes recorded per configuration")
    parser.add_argument("--samples", type=int, default=60, help="samples timed per configuration (median)")
    parser.add_argument("--only", default="", help="regex: measure only the configurations whose name matches")
    args, run = schema.start(parser, SUITE, argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, (modalities, points) in CONFIGS.items():
            if not re.search(args.only, name):
                continue
            root = Path(tmp) / name.replace(" ", "_").replace(",", "").replace("+", "and")
            record(root, modalities, points, args.episodes)
            stock, fast = (ms_per_sample(root, modalities, args.samples, use_fast) for use_fast in (False, True))
            rows.append({"config": name, "modalities": modalities, "num_points": points, "ms_per_sample": stock,
                         "s_per_batch_64": 64 * stock / 1e3, "fast_ms_per_sample": fast,
                         "fast_s_per_batch_64": 64 * fast / 1e3})
            print(json.dumps(rows[-1]), flush=True)
    settings = {"episodes": args.episodes, "samples": args.samples}
    schema.merge(args.results, SUITE, TITLE, section(rows, run.finish(), settings))


if __name__ == "__main__":
    main()
