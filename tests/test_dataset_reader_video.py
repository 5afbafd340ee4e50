"""The fast reader's video frame store (`lerobot_hemidiff.video_frames`) returns exactly what LeRobot's reader
decodes, on an ALOHA-like dataset written by LeRobot (two mp4 cameras, one PNG camera, 14-dim state, 50 fps):
HemiDiff's windows across episode boundaries, an episode subset with image transforms, uint8 frames, DataLoader
workers started by spawn and fork; a changed video is decoded again; a timestamp with no frame raises as LeRobot's
reader does; the disk limit and the off switch leave the videos to LeRobot's decoder."""

import logging
import shutil
import time

import numpy as np
import pytest
import torch
from lerobot.datasets.dataset_reader import DatasetReader
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.datasets.video_utils import decode_video_frames
from test_dataset_reader import assert_same_samples, fast_reader_installed, probe, read_all  # noqa: F401 (fixtures)
from torch.utils.data import DataLoader
from torchvision.transforms import v2

from lerobot_hemidiff import dataset_reader, video_frames

FPS = 50
FRAMES = 30
CAMERAS = {"observation.images.top": (48, 64, 3), "observation.images.wrist": (32, 40, 3)}
"""The video cameras and their (height, width, channels)."""
FEATURES = {
    "observation.state": {"dtype": "float32", "shape": (14,), "names": None},
    **{key: {"dtype": "video", "shape": shape, "names": ["height", "width", "channels"]}
       for key, shape in CAMERAS.items()},
    "observation.images.side": {"dtype": "image", "shape": (24, 32, 3), "names": ["height", "width", "channels"]},
    "action": {"dtype": "float32", "shape": (14,), "names": None},
}
WINDOWS = ({key: [-1 / FPS, 0.0] for key in FEATURES if key.startswith("observation.")}
           | {"action": [i / FPS for i in range(16)]})
"""HemiDiff's default windows at 50 fps: 2 observation steps, 16 actions."""


def write_dataset(root, seed: int, episodes: int = 3, frames: int = FRAMES):
    """`episodes` x `frames` random frames written by LeRobot with `use_videos=True` (its default AV1 encoder)."""
    dataset = LeRobotDataset.create(repo_id="local/tiny", fps=FPS, features=FEATURES, root=root, use_videos=True)
    rng = np.random.default_rng(seed)
    for _ in range(episodes):
        for _ in range(frames):
            dataset.add_frame({key: rng.integers(0, 255, feature["shape"], dtype=np.uint8)
                               if feature["dtype"] in ("video", "image")
                               else rng.standard_normal(feature["shape"]).astype(np.float32)
                               for key, feature in FEATURES.items()} | {"task": "transfer the cube"})
        dataset.save_episode()
    dataset.finalize()
    return root


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    return write_dataset(tmp_path_factory.mktemp("aloha") / "tiny", seed=0)


@pytest.fixture(scope="module")
def other_root(tmp_path_factory):
    """The same layout with other pixels: its videos replace `root`'s to change them."""
    return write_dataset(tmp_path_factory.mktemp("other") / "tiny", seed=1)


@pytest.fixture(autouse=True)
def frame_folder(tmp_path, monkeypatch):
    """A fresh frame folder per test (spawned DataLoader workers inherit the environment)."""
    folder = tmp_path / "frames"
    monkeypatch.setenv(video_frames.FOLDER, str(folder))
    monkeypatch.delenv(video_frames.SWITCH, raising=False)
    monkeypatch.delenv(video_frames.LIMIT_GB, raising=False)
    return folder


def entries(folder) -> list:
    return sorted(folder.rglob("*.npy"))


def stock_decoder_refused(monkeypatch):
    """Make LeRobot's per-sample video decoding fail, so that a read that succeeds was served by the frame store."""
    def refuse(self, query_timestamps, ep_idx):
        raise AssertionError(f"LeRobot's decoder was asked for {list(query_timestamps)} of episode {ep_idx}")
    monkeypatch.setattr(DatasetReader, "_query_videos", refuse)


def test_hemidiff_windows_over_videos_equal_lerobots_reader_and_come_from_the_store(root, frame_folder, monkeypatch):
    stock = read_all(root, fast=False, delta_timestamps=WINDOWS)
    stock_decoder_refused(monkeypatch)
    assert_same_samples(stock, read_all(root, fast=True, delta_timestamps=WINDOWS))
    assert len(entries(frame_folder)) == len(CAMERAS) * 3
    top = "observation.images.top"
    assert stock[0][top].shape == (2, 3, 48, 64) and stock[0][top].dtype == torch.float32
    assert stock[0][f"{top}_is_pad"].tolist() == [True, False] and torch.equal(stock[0][top][0], stock[0][top][1])
    assert not torch.equal(stock[5][top][0], stock[5][top][1])
    assert stock[FRAMES - 1]["action_is_pad"].sum() == 15 and stock[FRAMES]["episode_index"] == 1
    assert stock[FRAMES]["observation.images.wrist_is_pad"].tolist() == [True, False]


@pytest.mark.parametrize("kwargs", [
    dict(delta_timestamps=WINDOWS, episodes=[0, 2],
         image_transforms=v2.Compose([v2.ColorJitter(brightness=0.5), v2.RandomResizedCrop((24, 24), (0.8, 1.0))])),
    dict(delta_timestamps=WINDOWS, return_uint8=True),
    dict(),
], ids=["episode subset and transforms", "uint8", "no windows"])
def test_other_reads_of_the_videos_equal_lerobots_reader(root, monkeypatch, kwargs):
    stock = read_all(root, fast=False, **kwargs)
    stock_decoder_refused(monkeypatch)
    fast = read_all(root, fast=True, **kwargs)
    assert_same_samples(stock, fast)
    assert {int(sample["episode_index"]) for sample in fast} == set(kwargs.get("episodes", [0, 1, 2]))


def test_dataloader_workers_build_and_share_the_store(root, frame_folder, probe, tmp_path, monkeypatch):  # noqa: F811
    """Forked workers (which inherit the slowed decoder below) build each file once and read the files the other
    worker builds. Spawned workers (lerobot-train's default) build the same store after their own import of the
    plugin; `test_dataset_reader.py`'s DataLoader test reads a video dataset through them, and none is started here
    for its start-up cost (~15-50 s on 2 cores)."""
    dataset_reader.uninstall()
    stock = list(DataLoader(LeRobotDataset("local/tiny", root=root, delta_timestamps=WINDOWS), batch_size=3))
    dataset_reader.install()
    calls = tmp_path / "decode_calls.txt"

    def slow_decode(video, timestamps, *args, **kwargs):  # one frame per call (DECODE_BYTES = 1), 5 ms each
        time.sleep(0.005)
        with open(calls, "a") as log:
            log.write(f"{video} {timestamps[0]}\n")
        return decode_video_frames(video, timestamps, *args, **kwargs)

    monkeypatch.setattr(video_frames, "decode_video_frames", slow_decode)
    monkeypatch.setattr(video_frames, "DECODE_BYTES", 1)
    dataset = LeRobotDataset("local/tiny", root=root, delta_timestamps=WINDOWS)
    fast = list(DataLoader(dataset, batch_size=3, num_workers=2, multiprocessing_context="fork",
                           collate_fn=probe.collate))
    assert {worker for _, worker, _ in fast} == {0, 1}
    assert_same_samples(stock, [batch for batch, _, _ in fast])
    assert len(entries(frame_folder)) == len(CAMERAS) * 3  # built by the workers: this process read nothing
    assert not list(frame_folder.rglob("*.tmp"))
    decoded = calls.read_text().splitlines()
    assert len(decoded) == len(set(decoded)) == len(CAMERAS) * 3 * FRAMES  # each frame decoded once, in one worker


def test_a_changed_video_is_decoded_again(root, other_root, tmp_path, frame_folder):
    copy = shutil.copytree(root, tmp_path / "copy")
    before = read_all(copy, fast=True, delta_timestamps=WINDOWS)
    built = entries(frame_folder)
    for video in (other_root / "videos").rglob("*.mp4"):
        shutil.copyfile(video, copy / video.relative_to(other_root))
    stock = read_all(copy, fast=False, delta_timestamps=WINDOWS)
    assert_same_samples(stock, read_all(copy, fast=True, delta_timestamps=WINDOWS))
    assert not torch.equal(before[3]["observation.images.top"], stock[3]["observation.images.top"])
    assert len(entries(frame_folder)) == len(built) and not set(entries(frame_folder)) & set(built)


def outcome(dataset, index: int):
    """The sample, or the class and message of the error reading it raises."""
    try:
        return dataset[index]
    except Exception as error:  # compared with what LeRobot's reader raises
        return type(error), str(error)


def test_a_timestamp_with_no_frame_raises_as_lerobots_reader_does(root, tmp_path, frame_folder, caplog):
    short = write_dataset(tmp_path / "short", seed=2, episodes=1, frames=20)
    copy = shutil.copytree(root, tmp_path / "copy")
    wrist = "videos/observation.images.wrist/chunk-000/file-000.mp4"
    shutil.copyfile(short / wrist, copy / wrist)  # frames 0-19 of episode 0 only
    outcomes = {}
    for fast in (False, True):
        dataset_reader.install() if fast else dataset_reader.uninstall()
        dataset = LeRobotDataset("local/tiny", root=copy, delta_timestamps=WINDOWS)
        with caplog.at_level(logging.WARNING, logger="lerobot_hemidiff.video_frames"):
            outcomes[fast] = [outcome(dataset, i) for i in range(len(dataset))]
    errors = [i for i, result in enumerate(outcomes[False]) if isinstance(result, tuple)]
    assert errors == list(range(20, 3 * FRAMES))  # the window of frame 19 reaches back to frame 18 only
    assert "FrameTimestampError" in outcomes[False][20][0].__name__
    assert [outcomes[True][i] for i in errors] == [outcomes[False][i] for i in errors]
    assert_same_samples([outcomes[False][i] for i in range(20)], [outcomes[True][i] for i in range(20)])
    assert any("episode 0 of" in r.getMessage() and "decoded per sample by LeRobot" in r.getMessage()
               for r in caplog.records)


def test_it_says_where_the_frames_live_and_how_big_they_are(root, frame_folder, monkeypatch, caplog):
    with caplog.at_level(logging.INFO, logger="lerobot_hemidiff.video_frames"):
        read_all(root, fast=True, delta_timestamps=WINDOWS)
    lines = [r.getMessage() for r in caplog.records if "video frames of" in r.getMessage()]
    planned = 3 * FRAMES * sum(np.prod(shape) for shape in CAMERAS.values()) / 1e6
    assert len(lines) == 1 and str(frame_folder) in lines[0] and f": {planned:.0f} MB" in lines[0]
    assert f"{video_frames.SWITCH}=0" in lines[0]
    assert sum(path.stat().st_size for path in entries(frame_folder)) >= planned * 1e6
    monkeypatch.delenv(video_frames.FOLDER)
    monkeypatch.setenv("XDG_CACHE_HOME", str(frame_folder.parent / "xdg"))
    assert video_frames.default_folder() == frame_folder.parent / "xdg" / "lerobot_hemidiff" / "video_frames"


def test_frames_beyond_the_disk_limit_are_decoded_by_lerobot(root, frame_folder, monkeypatch, caplog):
    monkeypatch.setenv(video_frames.LIMIT_GB, "0.0001")  # 100 kB: less than the 1.3 MB of frames
    with caplog.at_level(logging.WARNING, logger="lerobot_hemidiff.video_frames"):
        fast = read_all(root, fast=True, delta_timestamps=WINDOWS)
    assert_same_samples(read_all(root, fast=False, delta_timestamps=WINDOWS), fast)
    assert not entries(frame_folder)
    assert any("would take 1 MB more" in r.getMessage() and f"raise {video_frames.LIMIT_GB}" in r.getMessage()
               for r in caplog.records)


def test_switched_off_videos_are_decoded_by_lerobot(root, frame_folder, monkeypatch):
    monkeypatch.setenv(video_frames.SWITCH, "0")
    stock = read_all(root, fast=False, delta_timestamps=WINDOWS)
    dataset_reader.install()
    dataset = LeRobotDataset("local/tiny", root=root, delta_timestamps=WINDOWS)
    assert_same_samples(stock, [dataset[i] for i in range(len(dataset))])
    assert dataset.reader._hemidiff_frames[1] is None and not frame_folder.exists()
