"""The fast LeRobotDataset reader returns exactly what LeRobot's reader returns (HemiDiff's windows and those of
LeRobot's act, diffusion and vqbet; images, videos and depth maps; in DataLoader workers started by spawn or fork); it
can be switched off; bad data gets an error that names the feature or the file."""

import contextlib
import importlib
import json
import logging
import os
import shutil
import subprocess
import sys

import bounded
import numpy as np
import pytest
import torch
from lerobot.configs import RGBEncoderConfig
from lerobot.datasets.dataset_reader import DatasetReader
from lerobot.datasets.factory import resolve_delta_timestamps
from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata
from lerobot.policies.factory import make_policy_config
from tiny_dataset import FEATURES, write_tiny_dataset
from torch.utils.data import DataLoader
from torchvision.transforms import v2

from lerobot_hemidiff import dataset_reader
from lerobot_hemidiff.dataset_reader import SWITCH, ColumnStore

OBSERVATION_KEYS = [key for key in FEATURES if key.startswith("observation.")]
HEMIDIFF_WINDOWS = {key: [-0.1, 0.0] for key in OBSERVATION_KEYS} | {"action": [i / 10 for i in range(16)]}


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    return write_tiny_dataset(tmp_path_factory.mktemp("data") / "tiny", episodes=3, frames=12)


@pytest.fixture(autouse=True)
def fast_reader_installed():
    assert dataset_reader.install(), "the fast reader should install on this lerobot"
    yield
    dataset_reader.install()


def read_all(root, fast: bool, **kwargs) -> list[dict]:
    """Every sample of the dataset, read by the fast or by LeRobot's reader (image transforms seeded per sample)."""
    dataset_reader.install() if fast else dataset_reader.uninstall()
    dataset = LeRobotDataset("local/tiny", root=root, **kwargs)
    samples = []
    for i in range(len(dataset)):
        torch.manual_seed(i)
        samples.append(dataset[i])
    return samples


def assert_same_samples(expected: list[dict], actual: list[dict]) -> None:
    """The same samples (or batches): keys in the same order, tensors of the same dtype, shape and values."""
    assert len(expected) == len(actual)
    for i, (want, got) in enumerate(zip(expected, actual, strict=True)):
        assert list(got) == list(want), f"sample {i}: keys differ"
        for key, value in want.items():
            if isinstance(value, torch.Tensor):
                assert got[key].dtype == value.dtype, f"sample {i} {key}: {got[key].dtype} vs {value.dtype}"
                assert got[key].shape == value.shape, f"sample {i} {key}: {got[key].shape} vs {value.shape}"
                assert torch.equal(got[key], value), f"sample {i} {key}: values differ"
            else:
                assert got[key] == value, f"sample {i} {key}"


def test_hemidiff_windows_equal_lerobots_reader(root):
    stock = read_all(root, fast=False, delta_timestamps=HEMIDIFF_WINDOWS)
    fast = read_all(root, fast=True, delta_timestamps=HEMIDIFF_WINDOWS)
    assert_same_samples(stock, fast)
    # the windows cross episode boundaries: the first and last frames are padded and clamped to their episode
    assert stock[0]["observation.state_is_pad"].tolist() == [True, False]
    assert stock[11]["action_is_pad"].sum() == 15 and stock[12]["action_is_pad"].sum() == 16 - 12
    assert stock[12]["observation.state_is_pad"].tolist() == [True, False]
    assert torch.equal(stock[0]["observation.pointcloud"][0], stock[0]["observation.pointcloud"][1])
    assert stock[12]["episode_index"] == 1


def test_episode_subset_and_image_transforms_equal_lerobots_reader(root):
    transforms = v2.Compose([v2.ColorJitter(brightness=0.5, contrast=0.5), v2.RandomResizedCrop((64, 64), (0.8, 1.0))])
    kwargs = dict(delta_timestamps=HEMIDIFF_WINDOWS, episodes=[0, 2], image_transforms=transforms)
    stock = read_all(root, fast=False, **kwargs)
    fast = read_all(root, fast=True, **kwargs)
    assert len(stock) == 24 and {int(s["episode_index"]) for s in stock} == {0, 2}
    assert_same_samples(stock, fast)
    untransformed = read_all(root, fast=True, delta_timestamps=HEMIDIFF_WINDOWS, episodes=[0, 2])
    assert not torch.equal(untransformed[5]["observation.images.top"], fast[5]["observation.images.top"])


def test_without_windows_a_sample_is_one_row(root):
    assert_same_samples(read_all(root, fast=False), read_all(root, fast=True))


def test_the_fast_reader_is_what_reads_and_a_sample_does_not_share_the_store(root):
    dataset = LeRobotDataset("local/tiny", root=root, delta_timestamps=HEMIDIFF_WINDOWS)
    first = dataset[3]
    store = dataset.reader._hemidiff_store
    assert isinstance(store, ColumnStore)
    assert store.tensors["observation.tactile"].shape == (36, 16, 16, 4)
    assert set(store.images) == {"observation.images.top"}
    state = first["observation.state"].clone()
    first["observation.state"].add_(1000.0)
    first["index"].add_(1000)
    assert torch.equal(dataset[3]["observation.state"], state)
    assert dataset[3]["index"] == 3


def test_a_dataset_too_large_for_memory_stays_on_lerobots_reader(root, monkeypatch, caplog):
    monkeypatch.setattr(dataset_reader, "MEMORY_SHARE", 0.0)
    with caplog.at_level(logging.INFO, logger="lerobot_hemidiff.dataset_reader"):
        fast = read_all(root, fast=True, delta_timestamps=HEMIDIFF_WINDOWS)
    assert any("exceed 0% of the available memory" in r.getMessage() for r in caplog.records)
    assert_same_samples(read_all(root, fast=False, delta_timestamps=HEMIDIFF_WINDOWS), fast)


def test_switched_off_lerobots_reader_is_used(root, monkeypatch):
    monkeypatch.setenv(SWITCH, "0")
    assert not dataset_reader.install()
    assert DatasetReader.get_item is dataset_reader._STOCK["get_item"]
    dataset = LeRobotDataset("local/tiny", root=root, delta_timestamps=HEMIDIFF_WINDOWS)
    dataset[0]
    assert getattr(dataset.reader, "_hemidiff_store", None) is None


def test_switch_off_reaches_a_fresh_process_that_imports_the_plugin():
    code = (
        "import lerobot_hemidiff\nfrom lerobot.datasets.dataset_reader import DatasetReader\n"
        "print(DatasetReader.get_item.__module__)"
    )
    expected = {"0": "lerobot.datasets.dataset_reader", "1": "lerobot_hemidiff.dataset_reader"}
    with contextlib.ExitStack() as running:  # both at once: their imports are the slow part
        runs = {value: running.enter_context(bounded.started(
            [sys.executable, "-c", code], env=os.environ | {SWITCH: value}, stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL, text=True)) for value in expected}
        for value, module in expected.items():
            out, _ = runs[value].communicate(timeout=120)
            assert runs[value].returncode == 0 and out.strip().splitlines()[-1] == module


def test_other_lerobot_versions_keep_lerobots_reader(monkeypatch):
    monkeypatch.setattr(dataset_reader, "version", lambda name: "0.7.0")
    assert not dataset_reader.install()
    assert DatasetReader.get_item is dataset_reader._STOCK["get_item"]


def test_it_says_once_that_it_is_in_use(root, monkeypatch, caplog):
    monkeypatch.setattr(dataset_reader, "_announced", False)
    with caplog.at_level(logging.INFO, logger="lerobot_hemidiff.dataset_reader"):
        for _ in range(2):
            dataset = LeRobotDataset("local/tiny", root=root, delta_timestamps=HEMIDIFF_WINDOWS)
            dataset[0], dataset[1]
    lines = [r.getMessage() for r in caplog.records if "fast LeRobotDataset reads" in r.getMessage()]
    assert len(lines) == 1 and f"{SWITCH}=0" in lines[0] and ">=0.6.1,<0.7" in lines[0]


def broken_copy(root, tmp_path, mutate):
    copy = tmp_path / "broken"
    shutil.copytree(root, copy)
    mutate(copy)
    return copy


def edit_info(root, edit):
    info_file = root / "meta" / "info.json"
    info = json.loads(info_file.read_text())
    edit(info["features"])
    info_file.write_text(json.dumps(info, indent=4))


def test_an_array_that_does_not_match_info_json_names_the_feature(root, tmp_path):
    def smaller_cloud(features):
        features["observation.pointcloud"]["shape"] = [16, 6]

    broken = broken_copy(root, tmp_path, lambda r: edit_info(r, smaller_cloud))
    dataset = LeRobotDataset("local/tiny", root=broken, delta_timestamps=HEMIDIFF_WINDOWS)
    with pytest.raises(ValueError, match=r"'observation.pointcloud'.*\(16, 6\).*\(32, 6\)"):
        dataset[0]


def test_a_declared_feature_missing_from_the_data_is_named(root, tmp_path):
    def extra(features):
        features["observation.extra"] = {"dtype": "float32", "shape": [3], "names": None}

    broken = broken_copy(root, tmp_path, lambda r: edit_info(r, extra))
    dataset = LeRobotDataset("local/tiny", root=broken)
    with pytest.raises(ValueError, match=r"'observation.extra' is declared in meta/info.json.*no such column"):
        dataset[0]


def test_a_corrupt_parquet_file_is_named(root, tmp_path):
    def truncate(copy):
        data_file = next((copy / "data").glob("*/*.parquet"))
        data_file.write_bytes(data_file.read_bytes()[:500])

    broken = broken_copy(root, tmp_path, truncate)
    with pytest.raises(ValueError, match=r"cannot read dataset file .*broken/data/chunk-000/file-000\.parquet"):
        LeRobotDataset("local/tiny", root=broken)[0]


VIDEO_FEATURES = {
    "observation.state": {"dtype": "float32", "shape": (4,), "names": None},
    "observation.images.front": {"dtype": "video", "shape": (16, 16, 3), "names": ["height", "width", "channels"]},
    "observation.images.depth": {"dtype": "image", "shape": (16, 16, 1), "names": ["height", "width", "channels"],
                                 "info": {"is_depth_map": True}},
    "observation.images.depth_video": {"dtype": "video", "shape": (16, 16, 1),
                                       "names": ["height", "width", "channels"], "info": {"is_depth_map": True}},
    "action": {"dtype": "float32", "shape": (4,), "names": None},
}
"""LeRobot's own camera kinds: an RGB mp4, a depth map stored as images (float metres, TIFF) and one stored as a
depth video (uint16 millimetres, 12-bit HEVC)."""


@pytest.fixture(scope="module")
def video_root(tmp_path_factory):
    """2 episodes of 10 frames written by LeRobot with `use_videos=True` (H.264: SVT-AV1 cannot encode 16x16)."""
    root = tmp_path_factory.mktemp("video") / "tiny"
    dataset = LeRobotDataset.create(repo_id="local/tiny", fps=10, features=VIDEO_FEATURES, root=root,
                                    use_videos=True, rgb_encoder=RGBEncoderConfig(vcodec="h264"))
    rng = np.random.default_rng(0)
    for _ in range(2):
        for _ in range(10):
            dataset.add_frame({
                "observation.state": rng.standard_normal(4).astype(np.float32),
                "observation.images.front": rng.integers(0, 255, (16, 16, 3), dtype=np.uint8),
                "observation.images.depth": rng.uniform(0.2, 2.0, (16, 16, 1)).astype(np.float32),
                "observation.images.depth_video": rng.integers(200, 2000, (16, 16, 1)).astype(np.uint16),
                "action": rng.standard_normal(4).astype(np.float32),
                "task": "lift the tray",
            })
        dataset.save_episode()
    dataset.finalize()
    return root


def lerobot_windows(policy_type: str, root) -> dict[str, list[float]] | None:
    """The delta_timestamps lerobot-train gives LeRobot's `policy_type` (its default config) on this dataset."""
    return resolve_delta_timestamps(make_policy_config(policy_type), LeRobotDatasetMetadata("local/tiny", root=root))


@pytest.mark.parametrize("policy_type", ["act", "diffusion", "vqbet"])
def test_lerobot_policies_windows_over_video_and_depth_equal_lerobots_reader(video_root, policy_type):
    windows = lerobot_windows(policy_type, video_root)
    transforms = v2.Compose([v2.ColorJitter(brightness=0.5), v2.RandomResizedCrop((12, 12), (0.8, 1.0))])
    kwargs = dict(delta_timestamps=windows, video_backend="pyav", image_transforms=transforms)
    stock = read_all(video_root, fast=False, **kwargs)
    fast = read_all(video_root, fast=True, **kwargs)
    assert_same_samples(stock, fast)
    dataset = LeRobotDataset("local/tiny", root=video_root, **kwargs)
    dataset[0]
    assert isinstance(dataset.reader._hemidiff_store, ColumnStore)  # the video dataset is on the fast path
    frames = dataset.meta.episodes[0]["dataset_to_index"]
    if policy_type == "act":  # no observation window: one frame per camera; a 100-action chunk padded past the end
        assert stock[0]["observation.images.front"].shape == (3, 12, 12)
        assert stock[0]["action_is_pad"].tolist() == [False] * frames + [True] * (100 - frames)
    else:
        steps = len(windows["observation.state"])
        assert stock[0]["observation.images.depth_video"].shape == (steps, 1, 16, 16)
        assert stock[0]["observation.images.front_is_pad"].tolist() == [True] * (steps - 1) + [False]
        assert stock[frames]["observation.state_is_pad"].tolist() == [True] * (steps - 1) + [False]
    depth = stock[3]["observation.images.depth"]  # stored in metres, read in LeRobot's default millimetres
    assert depth.dtype == torch.float32 and 200 <= depth.min() and depth.max() <= 2000


PROBE = '''"""A DataLoader worker's collate: the batch, the worker and the class of the store its copy of the dataset
read with. Imports LeRobot's and torch's modules only, as lerobot-train's spawned workers do."""
import torch
from torch.utils.data import default_collate


def collate(samples):
    worker = torch.utils.data.get_worker_info()
    store = getattr(worker.dataset.reader, "_hemidiff_store", None)
    return default_collate(samples), worker.id, type(store).__name__
'''


@pytest.fixture(scope="module")
def probe(tmp_path_factory):
    """The `PROBE` module, importable here and in spawned workers (which inherit `sys.path`)."""
    folder = tmp_path_factory.mktemp("probe")
    (folder / "reader_probe.py").write_text(PROBE)
    sys.path.insert(0, str(folder))
    yield importlib.import_module("reader_probe")
    sys.path.remove(str(folder))


@pytest.mark.parametrize("context", ["spawn", "fork"])  # lerobot-train's default; Python's default on Linux
def test_dataloader_workers_read_through_the_fast_reader_the_batches_of_lerobots(video_root, probe, context):
    windows = lerobot_windows("diffusion", video_root)
    dataset_reader.uninstall()
    stock = list(DataLoader(LeRobotDataset("local/tiny", root=video_root, delta_timestamps=windows,
                                           video_backend="pyav"), batch_size=3))
    dataset_reader.install()
    dataset = LeRobotDataset("local/tiny", root=video_root, delta_timestamps=windows, video_backend="pyav")
    fast = list(DataLoader(dataset, batch_size=3, num_workers=2, multiprocessing_context=context,
                           collate_fn=probe.collate))
    assert {worker for _, worker, _ in fast} == {0, 1}
    assert [store for _, _, store in fast] == ["ColumnStore"] * len(fast)
    assert len(stock) == 7
    assert_same_samples(stock, [batch for batch, _, _ in fast])
