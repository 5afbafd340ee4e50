"""Decoded video frames kept on disk, one file per camera and episode, for the fast dataset reader.

LeRobot's reader decodes the frames of every sample from its video file (a seek to the keyframe before them, then
decoding forward), so each sample pays a seek and a decode per camera. Every timestamp a sample queries is the
timestamp of a row of its own episode (windows are clamped to the episode), so `VideoFrames` decodes each camera's
episode once, with LeRobot's own `decode_video_frames` (the reader's backend and `tolerance_s`) at the timestamps of
the episode's rows, and writes the frames as the decoder returns them: RGB as uint8 (C, H, W), depth as the 12-bit
codes in uint16. A sample indexes that file, memory-mapped, at its window's rows and converts the frames as LeRobot's
reader does (RGB: float32 = uint8 / 255, which is what LeRobot computes, or uint8 with `return_uint8`; depth:
LeRobot's `dequantize_depth`), so it gets LeRobot's tensors bit for bit.

- Where: `HEMIDIFF_VIDEO_FRAMES_DIR`, default `~/.cache/lerobot_hemidiff/video_frames` (under `$XDG_CACHE_HOME` when
  set): one folder per video file, named by a digest of its absolute path, holding `ep<episode>-<digest>.npy`. Not
  under the dataset root: `LeRobotDataset.push_to_hub` uploads the root, and the Hub refuses files under `.cache/`.
- Keyed: the entry's digest covers the video file's absolute path, size and mtime, the backend, the tolerance and the
  queried timestamps. A changed video gets a new entry, and building it deletes the episode's old one.
- Built on first use of an episode, by the process that reads it first; DataLoader workers share the folder: an entry
  is written under a temporary name and renamed, under a per-episode lock file, so that no two processes decode the
  same episode and none reads a partial file.
- Bounded: the dataset's entries must fit, with what the folder holds already, in `HEMIDIFF_VIDEO_FRAMES_GB`
  (default: `DISK_SHARE` of the folder's free disk space plus what it holds); otherwise the dataset's videos are
  decoded per sample by LeRobot. Either way one log line says where the folder is and how big the entries are.
- An episode whose decoding fails (a row timestamp with no frame within `tolerance_s`, a frame index past the video's
  end, a file that cannot be written) is logged and left to LeRobot's decoder, which raises for the samples that
  query the missing frame, as it does without the store.

`HEMIDIFF_VIDEO_FRAMES=0` (read by `dataset_reader`) keeps the fast reader but decodes videos per sample with LeRobot.
"""

from __future__ import annotations

import fcntl
import hashlib
import logging
import os
import shutil
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from lerobot.datasets.dataset_reader import DatasetReader
from lerobot.datasets.depth_utils import dequantize_depth
from lerobot.datasets.video_utils import FrameTimestampError, decode_video_frames
from lerobot.utils.import_utils import get_safe_default_video_backend
from torch import Tensor

logger = logging.getLogger(__name__)

SWITCH = "HEMIDIFF_VIDEO_FRAMES"
"""Environment variable: `0` (or `false`, `off`) decodes videos per sample with LeRobot's reader."""
FOLDER = "HEMIDIFF_VIDEO_FRAMES_DIR"
"""Environment variable: the folder of the decoded frames (default `default_folder()`)."""
LIMIT_GB = "HEMIDIFF_VIDEO_FRAMES_GB"
"""Environment variable: the most gigabytes the folder may hold (default `DISK_SHARE` of the free disk space)."""
DISK_SHARE = 0.5
"""Without `LIMIT_GB`, the folder may hold this share of its free disk space plus what it holds already."""
DECODE_BYTES = 64 * 2**20
"""Frames are decoded and written in runs of about this many bytes (the memory one build holds)."""
BUILD_ERRORS = (FrameTimestampError, IndexError, OSError)
"""Decoding failures that leave an episode to LeRobot's decoder (which raises them again for its samples)."""


def default_folder() -> Path:
    """`$XDG_CACHE_HOME/lerobot_hemidiff/video_frames`, `~/.cache/...` when it is unset."""
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "lerobot_hemidiff" / "video_frames"


def secondary_worker() -> bool:
    """Whether this process is a DataLoader worker other than the first (which stay silent about the setup)."""
    worker = torch.utils.data.get_worker_info()
    return worker is not None and worker.id > 0


@dataclass(frozen=True)
class Entry:
    """One camera's episode: the video it is decoded from, at which timestamps, and the file its frames go to."""

    video: Path
    depth: bool
    """Whether the video is a depth map (decoded to 12-bit codes)."""
    timestamps: list[float]
    first_row: int
    """Absolute dataset index of the episode's first row (the entry's frame 0)."""
    file: Path
    nbytes: int
    """The file's size as planned from `meta/info.json` (frames x C x H x W x bytes per value)."""


class VideoFrames:
    """The decoded frames of a reader's video features, per camera and episode (see the module docstring).

    `read(key, episode, rows)` returns what LeRobot's `_query_videos` returns for camera `key` at the absolute
    dataset indices `rows` of `episode`, or None where the frames are not stored (the caller decodes them with
    LeRobot). `episode_timestamps[episode]` are the `timestamp` values of the episode's rows, in index order.
    """

    def __init__(self, reader: DatasetReader, episode_timestamps: dict[int, list[float]]):
        meta = reader._meta
        self.reader = reader
        self.backend = reader._video_backend or get_safe_default_video_backend()
        self.folder = Path(os.environ.get(FOLDER) or default_folder()).expanduser().resolve()
        self.entries: dict[tuple[str, int], Entry] = {}
        self.frames: dict[tuple[str, int], np.ndarray | None] = {}
        for episode, timestamps in episode_timestamps.items():
            row = meta.episodes[episode]
            for key in meta.video_keys:
                video = (reader.root / meta.get_video_file_path(episode, key)).resolve()
                shifted = [row[f"videos/{key}/from_timestamp"] + ts for ts in timestamps]  # as `_query_videos`
                depth = key in meta.depth_keys
                self.entries[key, episode] = Entry(
                    video, depth, shifted, row["dataset_from_index"], self.entry_file(video, episode, shifted),
                    len(shifted) * int(np.prod(meta.features[key]["shape"])) * (2 if depth else 1),
                )
        self.enabled = self.check_space()

    def entry_file(self, video: Path, episode: int, timestamps: list[float]) -> Path:
        """`<folder>/<digest of the video's path>/ep<episode>-<digest of everything the frames depend on>.npy`."""
        stat = video.stat()
        digest = hashlib.sha1(f"{video}|{stat.st_size}|{stat.st_mtime_ns}|{self.backend}|{self.reader._tolerance_s}|"
                              .encode())
        digest.update(np.asarray(timestamps, dtype=np.float64).tobytes())
        folder = self.folder / hashlib.sha1(str(video).encode()).hexdigest()[:16]
        return folder / f"ep{episode:06d}-{digest.hexdigest()[:16]}.npy"

    def check_space(self) -> bool:
        """Whether the entries not built yet fit in the folder's limit; logs where the frames live and their size."""
        quiet = secondary_worker()
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            if not quiet:
                logger.warning("lerobot_hemidiff: cannot create the video frame folder %s (%s): videos of %s are "
                               "decoded per sample by LeRobot; set %s to a writable folder", self.folder, error,
                               self.reader.root, FOLDER)
            return False
        held = sum(file_size(path) for path in self.folder.rglob("*.npy"))
        planned = sum(entry.nbytes for entry in self.entries.values())
        built = sum(file_size(entry.file) for entry in self.entries.values())
        limit = (float(os.environ[LIMIT_GB]) * 1e9 if os.environ.get(LIMIT_GB)
                 else DISK_SHARE * (shutil.disk_usage(self.folder).free + held))
        fits = held + planned - built <= limit
        if quiet:
            return fits
        what = (f"video frames of {self.reader.root} ({len(self.reader._meta.video_keys)} cameras x "
                f"{len({episode for _, episode in self.entries})} episodes)")
        if fits:
            logger.info("lerobot_hemidiff: %s are decoded once into %s: %.0f MB (%.0f MB built already); the folder "
                        "holds %.0f MB of its %.0f MB limit (%s); %s=0 decodes per sample with LeRobot",
                        what, self.folder, planned / 1e6, built / 1e6, held / 1e6, limit / 1e6, LIMIT_GB, SWITCH)
        else:
            logger.warning("lerobot_hemidiff: %s would take %.0f MB more in %s, which holds %.0f MB of its %.0f MB "
                           "limit: they are decoded per sample by LeRobot; raise %s, empty the folder or set %s",
                           what, (planned - built) / 1e6, self.folder, held / 1e6, limit / 1e6, LIMIT_GB, FOLDER)
        return fits

    def read(self, key: str, episode: int, rows: list[int]) -> Tensor | None:
        """Camera `key`'s frames at absolute indices `rows` of `episode`, as LeRobot's `_query_videos` returns them
        (one frame: (C, H, W); several: (T, C, H, W)); None when the episode's frames are not stored."""
        frames = self.frames[key, episode] if (key, episode) in self.frames else self.load(key, episode)
        if frames is None:
            return None
        codes = torch.from_numpy(np.asarray(frames[np.asarray(rows) - self.entries[key, episode].first_row]))
        if self.entries[key, episode].depth:
            encoder = self.reader._depth_encoder_configs[key]
            codes = dequantize_depth(codes, depth_min=encoder.depth_min, depth_max=encoder.depth_max,
                                     shift=encoder.shift, use_log=encoder.use_log,
                                     output_unit=self.reader._depth_output_unit)
        elif not self.reader._return_uint8:
            codes = codes.type(torch.float32) / 255
        return codes.squeeze(0)

    def load(self, key: str, episode: int) -> np.ndarray | None:
        """The entry's frames, memory-mapped, built first when no process has; None when it cannot be built."""
        entry = self.entries[key, episode]
        frames = None
        if self.enabled:
            try:
                entry.file.parent.mkdir(exist_ok=True)
                with locked(entry.file.parent / f"ep{episode:06d}.lock"):
                    if not entry.file.exists():
                        self.build(entry, episode)
                    frames = np.load(entry.file, mmap_mode="r")
            except BUILD_ERRORS as error:
                logger.warning("lerobot_hemidiff: episode %d of %s is decoded per sample by LeRobot: %s",
                               episode, entry.video, error)
        self.frames[key, episode] = frames
        return frames

    def build(self, entry: Entry, episode: int) -> None:
        """Decode `entry` with LeRobot's decoder into a temporary file, rename it to `entry.file` and delete the
        episode's other entries (older versions of the video) and leftovers. The caller holds the episode's lock."""
        for stale in entry.file.parent.glob(f"ep{episode:06d}-*"):
            stale.unlink()
        partial = entry.file.with_name(f"{entry.file.name}.{os.getpid()}.tmp")
        try:
            out, start = None, 0
            while start < len(entry.timestamps):
                count = max(1, DECODE_BYTES * len(entry.timestamps) // max(entry.nbytes, 1))
                chunk = decode_video_frames(entry.video, entry.timestamps[start:start + count],
                                            self.reader._tolerance_s, self.backend, return_uint8=True,
                                            is_depth=entry.depth).numpy()
                if out is None:
                    out = np.lib.format.open_memmap(partial, mode="w+", dtype=chunk.dtype,
                                                    shape=(len(entry.timestamps), *chunk.shape[1:]))
                out[start:start + len(chunk)] = chunk
                start += len(chunk)
            out.flush()
            del out
            os.replace(partial, entry.file)
        finally:
            partial.unlink(missing_ok=True)


def file_size(path: Path) -> int:
    """The size of the file `path`; 0 when there is none (another process may delete an entry at any time)."""
    try:
        return path.stat().st_size
    except FileNotFoundError:
        return 0


@contextmanager
def locked(path: Path):
    """Hold an exclusive lock on the file `path` (created if missing), across processes."""
    with open(path, "a") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)
