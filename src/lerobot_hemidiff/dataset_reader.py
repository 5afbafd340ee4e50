"""Fast sample reads for LeRobotDataset: array columns held as tensors, images decoded only at the rows a sample uses.

LeRobot 0.6's `DatasetReader.get_item` formats whole rows, every column, through Python lists once for the sample's
frame and once more per delta index (`hf_transform_to_torch`), so a sample with a 2-step observation window and a
16-action chunk decodes every point cloud, tactile map and image of ~20 rows. `install()` replaces `get_item` with
`read_item`, which returns the same dictionary (keys, values, dtypes, `*_is_pad`, episode clamping, image transforms,
depth units, `task`) from a `ColumnStore`:

- numeric and boolean columns (scalars, sequences, ArrayXD) are read once per process into tensors, with the dtypes
  LeRobot's formatter gives them (floats -> float32, integers -> int64, bool -> bool), and a sample indexes them;
- image columns (PNG in the parquet files) are decoded only at the rows of the sample, by the dataset's own
  `datasets.Image` feature, into the same float32 CHW tensors as LeRobot's;
- video features are decoded once per camera and episode by LeRobot's own decoder into memory-mapped files
  (`video_frames.VideoFrames`: where they live, how they are keyed and bounded), and a sample indexes them; an
  episode the store does not hold, or every video with `HEMIDIFF_VIDEO_FRAMES=0`, goes through LeRobot's decoder.

The store checks the columns against `meta/info.json` (every declared feature present, every array of its declared
shape) and names the feature on a mismatch; a parquet file that cannot be read is named too. A dataset with columns
of a kind the store does not hold (strings, language columns, nullable columns), or whose arrays would take more than
`MEMORY_SHARE` of the available memory, stays on LeRobot's reader (logged).

The replacement is written for `SUPPORTED_LEROBOT`; on any other version `install()` leaves LeRobot alone. Set
`HEMIDIFF_FAST_DATASET=0` to use LeRobot's reader. Installed when `lerobot_hemidiff` is imported, i.e. in every
LeRobot CLI through the plugin discovery. That discovery runs in the CLI's main process only, so a reader pickled into
a spawned DataLoader worker (lerobot-train's default start method) is rebuilt by `rebuild_reader`, whose import
installs the fast reader in the worker too; its stores stay behind (each process builds its own column store and
maps the shared video frame files).
"""

from __future__ import annotations

import logging
import os
from importlib.metadata import version

import datasets
import numpy as np
import psutil
import pyarrow as pa
import pyarrow.parquet as pq
import torch
from lerobot.configs import DEPTH_METER_UNIT
from lerobot.datasets.dataset_reader import DatasetReader
from lerobot.datasets.depth_utils import MM_PER_METRE
from lerobot.datasets.io_utils import pil_to_chw_tensor
from lerobot.datasets.language import LANGUAGE_COLUMNS
from packaging.specifiers import SpecifierSet
from torch import Tensor

from lerobot_hemidiff import video_frames
from lerobot_hemidiff.video_frames import VideoFrames, secondary_worker

logger = logging.getLogger(__name__)

SUPPORTED_LEROBOT = ">=0.6.1,<0.7"
"""LeRobot versions whose `DatasetReader` internals `read_item` reproduces."""
SWITCH = "HEMIDIFF_FAST_DATASET"
"""Environment variable: `0` (or `false`, `off`) keeps LeRobot's own reader."""
MEMORY_SHARE = 0.5
"""The array columns are held in memory only when they fit in this share of the available memory."""
_STOCK = {
    "get_item": DatasetReader.get_item, "load": DatasetReader._load_hf_dataset, "reduce": DatasetReader.__reduce__,
}
_announced = False


def enabled(switch: str = SWITCH) -> bool:
    """Whether the environment variable `switch` (`SWITCH` or `video_frames.SWITCH`) allows its part of the fast
    reader (default: yes)."""
    return os.environ.get(switch, "1").strip().lower() not in ("0", "false", "off", "no")


def install() -> bool:
    """Replace `DatasetReader.get_item` with `read_item` when the installed LeRobot is supported and `SWITCH` allows;
    return whether it is installed. `uninstall()` restores LeRobot's methods."""
    if not enabled() or version("lerobot") not in SpecifierSet(SUPPORTED_LEROBOT):
        uninstall()
        return False
    DatasetReader.get_item = read_item
    DatasetReader._load_hf_dataset = load_hf_dataset_naming_bad_files
    DatasetReader.__reduce__ = reduce_reader
    return True


def uninstall() -> None:
    """Restore LeRobot's own reader methods."""
    DatasetReader.get_item = _STOCK["get_item"]
    DatasetReader._load_hf_dataset = _STOCK["load"]
    DatasetReader.__reduce__ = _STOCK["reduce"]


def reduce_reader(self: DatasetReader) -> tuple:
    """Pickle a reader as `rebuild_reader(its attributes but the stores)`: unpickling imports this module."""
    return rebuild_reader, ({key: value for key, value in self.__dict__.items() if not key.startswith("_hemidiff")},)


def rebuild_reader(state: dict) -> DatasetReader:
    """The reader pickled by `reduce_reader`, in a process where importing `lerobot_hemidiff` installed the fast
    reader (unless `SWITCH` keeps LeRobot's)."""
    reader = DatasetReader.__new__(DatasetReader)
    reader.__dict__.update(state)
    return reader


class ColumnStore:
    """The columns of one loaded `hf_dataset` (rows in its order), read for random access.

    `tensors[key]` is a (rows, *shape) tensor for each numeric or boolean column; `images[key]` the raw image
    column, decoded per row on request. Raises ValueError, naming the feature, when a column declared in
    `meta/info.json` is missing or holds arrays of another shape; `Unsupported` when a column is of a kind it does
    not hold.
    """

    class Unsupported(Exception):
        """A column the store does not hold (the dataset stays on LeRobot's reader)."""

    def __init__(self, hf_dataset: datasets.Dataset, meta_features: dict[str, dict]):
        self.source = hf_dataset
        self.tensors: dict[str, Tensor] = {}
        self.images: dict[str, tuple[datasets.Image, pa.ChunkedArray]] = {}
        self.columns = list(hf_dataset.features)
        table = hf_dataset.data
        for key, feature in meta_features.items():
            missing = key not in hf_dataset.features or table.column(key).null_count == len(table)
            if feature["dtype"] != "video" and key not in LANGUAGE_COLUMNS and missing and len(table):
                raise ValueError(
                    f"feature {key!r} is declared in meta/info.json but the dataset's parquet files have no such "
                    f"column (columns: {[k for k in self.columns if table.column(k).null_count < len(table)]})"
                )
        array_bytes = sum(table.column(k).nbytes for k, f in hf_dataset.features.items()
                          if not isinstance(f, datasets.Image))
        if array_bytes > MEMORY_SHARE * psutil.virtual_memory().available:
            raise self.Unsupported(f"its array columns ({array_bytes / 1e9:.1f} GB) exceed {MEMORY_SHARE:.0%} of the "
                                   "available memory")
        for key, hf_feature in hf_dataset.features.items():
            column = table.column(key)
            if key in LANGUAGE_COLUMNS or column.null_count:
                raise self.Unsupported(f"column {key!r} ({'language' if key in LANGUAGE_COLUMNS else 'has nulls'})")
            if isinstance(hf_feature, datasets.Image):
                self.images[key] = (hf_feature, column)
                continue
            values = column_to_numpy(key, column)
            declared = meta_features.get(key, {}).get("shape")
            if declared is not None and tuple(declared) != (1,) and values.shape[1:] != tuple(declared):
                raise ValueError(
                    f"feature {key!r}: meta/info.json declares shape {tuple(declared)}, the parquet data holds "
                    f"{values.shape[1:]}"
                )
            self.tensors[key] = torch.from_numpy(values).to(torch_dtype(key, values.dtype))
        index = self.tensors["index"]
        self.relative = torch.full((int(index.max()) + 1,), -1, dtype=torch.long)
        self.relative[index] = torch.arange(len(index))

    @property
    def nbytes(self) -> int:
        return sum(t.numel() * t.element_size() for t in self.tensors.values())

    def rows(self, key: str, relative: Tensor | int) -> Tensor:
        """Column `key` at relative row(s) `relative`, as LeRobot's formatter returns it (stacked for a list)."""
        if key in self.tensors:
            rows = self.tensors[key][relative]
            return rows.clone() if isinstance(relative, int) else rows  # a row is a view: never hand out the store
        feature, column = self.images[key]
        if isinstance(relative, int):
            return pil_to_chw_tensor(feature.decode_example(column[relative].as_py()))
        return torch.stack([pil_to_chw_tensor(feature.decode_example(column[i].as_py())) for i in relative.tolist()])

    def row(self, idx: int, skip: set[str]) -> dict[str, Tensor]:
        """Every column at relative row `idx` except those in `skip` (filled by the caller), in the dataset's
        column order."""
        return {key: self.rows(key, idx) for key in self.columns if key not in skip}


def column_to_numpy(key: str, column: pa.ChunkedArray) -> np.ndarray:
    """A numeric, boolean or fixed-shape nested-list column as one (rows, *shape) array; `Unsupported` otherwise."""
    arrays = [chunk.storage if isinstance(chunk, pa.ExtensionArray) else chunk for chunk in column.chunks]
    shape: tuple[int, ...] = ()
    flat = []
    for array in arrays:
        dims = []
        while pa.types.is_list(array.type) or pa.types.is_fixed_size_list(array.type) or pa.types.is_large_list(
            array.type
        ):
            lengths = np.unique(array.value_lengths().to_numpy(zero_copy_only=False)) if len(array) else []
            if len(lengths) > 1:
                raise ValueError(f"feature {key!r}: rows hold arrays of different lengths {lengths.tolist()}")
            dims.append(int(lengths[0]) if len(lengths) else 0)
            array = array.flatten()
        if not (pa.types.is_integer(array.type) or pa.types.is_floating(array.type) or pa.types.is_boolean(array.type)):
            raise ColumnStore.Unsupported(f"column {key!r} of type {column.type}")
        if flat and tuple(dims) != shape:
            raise ValueError(f"feature {key!r}: parquet chunks hold arrays of shapes {shape} and {tuple(dims)}")
        shape = tuple(dims)
        flat.append(array.to_numpy(zero_copy_only=False))
    if not flat:
        raise ColumnStore.Unsupported(f"column {key!r} is empty")
    return np.concatenate(flat).reshape(-1, *shape)


def torch_dtype(key: str, dtype: np.dtype) -> torch.dtype:
    """The dtype `torch.tensor` gives LeRobot's formatted Python values: float32, int64 or bool."""
    if np.issubdtype(dtype, np.floating):
        return torch.float32
    if np.issubdtype(dtype, np.integer):
        return torch.int64
    if dtype == np.bool_:
        return torch.bool
    raise ColumnStore.Unsupported(f"column {key!r} of dtype {dtype}")


def column_store(reader: DatasetReader) -> ColumnStore | None:
    """The reader's store, built on first use for its current `hf_dataset`; None keeps it on LeRobot's path."""
    cached = getattr(reader, "_hemidiff_store", None)
    if cached is not None and (cached is False or cached.source is reader.hf_dataset):
        return cached or None
    try:
        store = ColumnStore(reader.hf_dataset, reader._meta.features)
    except ColumnStore.Unsupported as reason:
        logger.info("lerobot_hemidiff: LeRobot's dataset reader is used for %s: %s", reader.root, reason)
        reader._hemidiff_store = False
        return None
    reader._hemidiff_store = store
    announce(store)
    return store


def frame_store(reader: DatasetReader, store: ColumnStore) -> VideoFrames | None:
    """The reader's video frame store for its current column store, planned on first use; None when the dataset has
    no video or `video_frames.SWITCH` keeps LeRobot's decoder."""
    cached_for, cached = getattr(reader, "_hemidiff_frames", (None, None))
    if cached_for is store:
        return cached
    frames = None
    if reader._meta.video_keys and enabled(video_frames.SWITCH):
        episodes = {ep: reader._meta.episodes[ep] for ep in torch.unique(store.tensors["episode_index"]).tolist()}
        frames = VideoFrames(reader, {
            ep: store.rows("timestamp", relative_rows(reader, store, range(row["dataset_from_index"],
                                                                           row["dataset_to_index"]))).tolist()
            for ep, row in episodes.items()
        })
    reader._hemidiff_frames = (store, frames)
    return frames


def announce(store: ColumnStore) -> None:
    """Say once per run (not again in each DataLoader worker) that the fast reader is in use."""
    global _announced
    if _announced or secondary_worker():
        return
    _announced = True
    logger.info(
        "lerobot_hemidiff: fast LeRobotDataset reads (written for lerobot%s, installed %s): %d array columns in "
        "memory (%.0f MB), %d image columns decoded per sample row; %s=0 restores LeRobot's reader",
        SUPPORTED_LEROBOT, version("lerobot"), len(store.tensors), store.nbytes / 1e6, len(store.images), SWITCH,
    )


def relative_rows(reader: DatasetReader, store: ColumnStore, absolute) -> Tensor:
    """The store's rows at the absolute dataset indices `absolute`, mapped as LeRobot maps them: through the index
    column for an episode selection, as themselves for a whole dataset."""
    absolute = torch.tensor(list(absolute))
    return absolute if reader._absolute_to_relative_idx is None else store.relative[absolute]


def read_item(self: DatasetReader, idx) -> dict:
    """`DatasetReader.get_item` from the reader's `ColumnStore`: the same dictionary, read column-wise."""
    store = column_store(self)
    if store is None:
        return _STOCK["get_item"](self, idx)
    idx = int(idx)
    queried = set(self.delta_indices or ()) - set(self._meta.video_keys)
    item = store.row(idx, skip=queried)
    ep_idx, abs_idx = int(store.tensors["episode_index"][idx]), int(store.tensors["index"][idx])

    query_indices = None
    if self.delta_indices is not None:
        query_indices, padding = self._get_query_indices(abs_idx, ep_idx)
        relative = {key: relative_rows(self, store, q) for key, q in query_indices.items()}
        item |= {key: store.rows(key, rel) for key, rel in relative.items() if key in queried}
        item |= padding
        item = {key: item[key] for key in [*store.columns, *padding] if key in item}  # LeRobot's key order

    if self._meta.video_keys:
        item = {**read_videos(self, store, ep_idx, abs_idx, query_indices), **item}

    if self._image_transforms is not None:
        for cam in self._meta.camera_keys:
            if cam not in self._meta.depth_keys:
                item[cam] = self._image_transforms(item[cam])
    for key, unit in self._image_depth_units.items():
        if key in item and unit is not None and unit != self._depth_output_unit:
            item[key] = item[key] * MM_PER_METRE if unit == DEPTH_METER_UNIT else item[key] / MM_PER_METRE
    item["task"] = self._meta.tasks.iloc[int(item["task_index"])].name
    return item


def read_videos(reader: DatasetReader, store: ColumnStore, ep_idx: int, abs_idx: int,
                query_indices: dict[str, list[int]] | None) -> dict[str, Tensor]:
    """Every video feature of the sample at absolute index `abs_idx`, as LeRobot's `_query_videos` returns it: from
    the frame store, or decoded by LeRobot for the cameras whose episode it does not hold."""
    rows = {key: query_indices[key] if query_indices and key in query_indices else [abs_idx]
            for key in reader._meta.video_keys}
    frames = frame_store(reader, store)
    videos = {key: frames.read(key, ep_idx, key_rows) if frames is not None else None for key, key_rows in rows.items()}
    missing = {key: store.rows("timestamp", relative_rows(reader, store, key_rows)).tolist()
               for key, key_rows in rows.items() if videos[key] is None}
    decoded = reader._query_videos(missing, ep_idx) if missing else {}
    return {key: decoded[key] if value is None else value for key, value in videos.items()}


def load_hf_dataset_naming_bad_files(self: DatasetReader) -> datasets.Dataset:
    """LeRobot's `_load_hf_dataset`; when it fails on a parquet file that cannot be read, the error names it."""
    try:
        return _STOCK["load"](self)
    except Exception as error:  # datasets wraps a bad file in DatasetGenerationError: find the file
        for path in sorted((self.root / "data").glob("*/*.parquet")):
            try:
                pq.read_table(path)
            except (pa.ArrowException, OSError) as file_error:
                raise ValueError(f"cannot read dataset file {path}: {file_error}") from error
        raise
