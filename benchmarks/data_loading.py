"""Training-sample cost of LeRobotDataset per recorded modality set, LeRobot's reader vs this project's fast reader.

Run from the repository root:

    MUJOCO_GL=egl .venv/bin/python -m benchmarks.data_loading --episodes 4 --samples 40
    MUJOCO_GL=egl .venv/bin/python -m benchmarks.data_loading --episodes 4 --samples 40 --only video
    MUJOCO_GL=egl .venv/bin/python -m benchmarks.data_loading --episodes 1 --samples 5 --only state --results /tmp/d

For each configuration, ``hemidiff-demos`` records ``--episodes`` LiftTray episodes into a temporary dataset;
then ``LeRobotDataset`` with HemiDiff's default windows (2 observation steps, 16 actions) is indexed
``--samples`` times at spread-out frames, as lerobot-train's data loader does, once with LeRobot's own reader
(``HEMIDIFF_FAST_DATASET`` off) and once with ``lerobot_hemidiff.dataset_reader``, and the median milliseconds per
sample are reported, with the time a batch of 64 takes in one loader process. LeRobot 0.6 decodes non-video
features row by row into Python lists (``hf_transform_to_torch``), and every delta-timestamp query decodes whole
rows, so array-valued features (point clouds, tactile pads) are paid for on every one of the ~20 rows a sample
touches; the fast reader indexes in-memory columns.

The ``video`` configurations record two cameras (``top``, ``left_wrist``) as PNG and convert them to LeRobot's video
format (LeRobot's ``convert_image_to_video_dataset``, its default AV1 encoder); each is read by LeRobot's reader, by
the fast reader with videos decoded per sample by LeRobot (``HEMIDIFF_VIDEO_FRAMES=0``) and by the fast reader with
its frame store (``lerobot_hemidiff.video_frames``), each timed alone; the store's first use (decoding every episode
into an empty frame folder) is timed apart from the per-sample reads.

Writes ``benchmarks/results/data_loading/`` (``results.json``, ``report.md``): the ``samples`` section from the
array and PNG configurations, ``video_samples`` from the video ones. A run replaces only the sections it measured
rows for, so ``--only video`` leaves ``samples`` as it was (while ``--only state`` replaces ``samples`` by its one row).
"""

from __future__ import annotations

import argparse
import json
import os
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
VIDEO_CONFIGS = {
    "video: 2 cameras 96x128": (96, 128),
    "video: 2 cameras 480x640": (480, 640),
}
"""Name -> the cameras' (height, width): the training size of the main job's images, and ALOHA's recorded size."""
VIDEO_CAMERAS = ["top", "left_wrist"]
VIDEO_COLUMNS = [
    schema.column("config", "recorded"),
    schema.column("frames", "frames"),
    schema.column("ms_per_sample", "LeRobot's reader: ms per sample", "{ms_per_sample:.1f}"),
    schema.column("no_store_ms_per_sample", "fast reader, videos decoded per sample: ms",
                  "{no_store_ms_per_sample:.1f}"),
    schema.column("store_ms_per_sample", "fast reader + frame store: ms per sample", "{store_ms_per_sample:.2f}"),
    schema.column("store_build_s", "frame store first use: s", "{store_build_s:.2f}"),
    schema.column("store_mb", "frame store: MB", "{store_mb:.0f}"),
    schema.column("speed_up", "speed-up", "{speed_up:.0f}x"),
]
VIDEO_DESCRIPTION = ("Two video cameras (AV1, LeRobot's default encoder) + the 14-dim state; one sample = 2 "
                     "observation steps of the state and both cameras + 16 actions; median over spread-out frames. "
                     "The frame store's first use decodes every episode of both cameras once, into an empty folder "
                     "(one sample read per episode); its per-sample time is measured after. Speed-up: LeRobot's "
                     "reader over the frame store.")
DESCRIPTION = ("One sample = 2 observation steps of the state and each modality + 16 actions (HemiDiff's default "
               "windows); median over spread-out frames; point clouds cropped as in the main job. 2048 points: a "
               "dense cloud, as a DP3-style expert reads before its own crop and farthest-point sampling inside the "
               "policy (whose cost per training step is in training_speed).")


def record(root: Path, modalities: list[str], points: int, episodes: int) -> None:
    runner.run([runner.BIN / "hemidiff-demos", "--task", "LiftTray-v0", "--episodes", episodes, "--root", root,
                "--num-points", points, *MAIN_JOB.crop_flags(),
                "--cameras", "top",
                "--modalities", *modalities])


def to_video(root: Path) -> Path:
    """The PNG dataset at `root` converted to LeRobot's video format, at `root`_video."""
    from lerobot.datasets.dataset_tools import convert_image_to_video_dataset
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    video_root = root.with_name(root.name + "_video")
    convert_image_to_video_dataset(LeRobotDataset("local/data_loading", root=root), output_dir=video_root,
                                   repo_id="local/data_loading", num_workers=1)
    return video_root


def training_dataset(root: Path, modalities: list[str], fast: bool):
    """The dataset at `root` with HemiDiff's default windows over the state and `modalities`, read by the fast
    reader or by LeRobot's."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata
    from lerobot.utils.feature_utils import dataset_to_policy_features

    from lerobot_hemidiff import dataset_reader

    dataset_reader.install() if fast else dataset_reader.uninstall()
    features = dataset_to_policy_features(LeRobotDatasetMetadata("local/data_loading", root=root).features)
    observation = [OBS_STATE, *(key for m in modalities for key in modality_keys(m, features))]
    delta = {key: [-0.1, 0.0] for key in observation} | {ACTION: [i / 10 for i in range(16)]}
    return LeRobotDataset("local/data_loading", root=root, delta_timestamps=delta)


def ms_per_sample(root: Path, modalities: list[str], samples: int, fast: bool) -> float:
    dataset = training_dataset(root, modalities, fast)
    dataset[0]  # warm-up
    times = []
    for i in range(samples):
        start = time.perf_counter()
        dataset[(i * 37) % len(dataset)]
        times.append(time.perf_counter() - start)
    return 1e3 * sorted(times)[len(times) // 2]


def video_row(root: Path, samples: int, frames_folder: Path) -> dict:
    """LeRobot's reader, the fast reader without and with its frame store on the video dataset at `root`, each
    timed alone; the store first built from an empty `frames_folder`."""
    from lerobot_hemidiff import video_frames

    os.environ[video_frames.FOLDER] = str(frames_folder)
    os.environ[video_frames.SWITCH] = "0"
    stock, no_store = (ms_per_sample(root, ["rgb"], samples, use_fast) for use_fast in (False, True))
    os.environ[video_frames.SWITCH] = "1"
    dataset = training_dataset(root, ["rgb"], fast=True)
    start = time.perf_counter()
    for episode in range(dataset.meta.total_episodes):
        dataset[dataset.meta.episodes[episode]["dataset_from_index"]]
    build_s = time.perf_counter() - start
    store = ms_per_sample(root, ["rgb"], samples, fast=True)
    return {"frames": len(dataset), "ms_per_sample": stock, "no_store_ms_per_sample": no_store,
            "store_ms_per_sample": store, "store_build_s": build_s,
            "store_mb": sum(path.stat().st_size for path in frames_folder.rglob("*.npy")) / 1e6,
            "speed_up": stock / store}


def measure(args: argparse.Namespace, tmp: Path) -> tuple[list[dict], list[dict]]:
    """The rows of the configurations `args.only` selects: array/PNG ones, video ones."""
    rows, video_rows = [], []
    for name, (modalities, points) in CONFIGS.items():
        if not re.search(args.only, name):
            continue
        root = tmp / name.replace(" ", "_").replace(",", "").replace("+", "and")
        record(root, modalities, points, args.episodes)
        stock, fast = (ms_per_sample(root, modalities, args.samples, use_fast) for use_fast in (False, True))
        rows.append({"config": name, "modalities": modalities, "num_points": points, "ms_per_sample": stock,
                     "s_per_batch_64": 64 * stock / 1e3, "fast_ms_per_sample": fast,
                     "fast_s_per_batch_64": 64 * fast / 1e3, "speed_up": stock / fast})
        print(json.dumps(rows[-1]), flush=True)
    for name, (height, width) in VIDEO_CONFIGS.items():
        if not re.search(args.only, name):
            continue
        root = tmp / f"video_{height}x{width}"
        runner.run([runner.BIN / "hemidiff-demos", "--task", "LiftTray-v0", "--episodes", args.episodes,
                    "--root", root, "--cameras", *VIDEO_CAMERAS, "--image-size", height, width, "--modalities", "rgb"])
        video_rows.append({"config": name, "cameras": VIDEO_CAMERAS, "image_size": [height, width],
                           **video_row(to_video(root), args.samples, tmp / f"frames_{height}x{width}")})
        print(json.dumps(video_rows[-1]), flush=True)
    return rows, video_rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=5, help="episodes recorded per configuration")
    parser.add_argument("--samples", type=int, default=60, help="samples timed per configuration (median)")
    parser.add_argument("--only", default="", help="regex: measure only the configurations whose name matches")
    args, run = schema.start(parser, SUITE, argv)
    with tempfile.TemporaryDirectory() as tmp:
        rows, video_rows = measure(args, Path(tmp))
    prov, settings = run.finish(), {"episodes": args.episodes, "samples": args.samples}
    sections = [
        schema.section(name, title, columns, section_rows, provenance=prov, settings=settings, description=text)
        for name, title, columns, section_rows, text in (
            ("samples", "Milliseconds per training sample, LeRobot's reader vs the fast reader", COLUMNS, rows,
             DESCRIPTION),
            ("video_samples", "Milliseconds per training sample from video cameras, with and without the frame "
             "store", VIDEO_COLUMNS, video_rows, VIDEO_DESCRIPTION),
        ) if section_rows
    ]
    schema.merge(args.results, SUITE, TITLE, *sections)


if __name__ == "__main__":
    main()
