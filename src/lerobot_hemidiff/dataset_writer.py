"""Write ``gym_bimanual`` episodes into a local LeRobot v3 dataset, safely appendable across runs.

How LeRobot 0.6.1 writes (``lerobot/datasets/dataset_writer.py``, ``dataset_metadata.py``): ``save_episode`` appends
the frames to an open ``ParquetWriter`` (its footer is written only when the writer closes), buffers the episode's
row of ``meta/episodes`` (flushed every 10 episodes or on close), and rewrites ``meta/info.json`` /
``meta/stats.json`` at once. Only ``finalize()`` makes the files readable, so a run killed mid-way leaves
``info.json`` counting episodes whose data cannot be read.

This writer therefore runs one LeRobot write session per episode: the dataset is created empty
(``LeRobotDataset.create``, images stored as PNG, no videos; beside the root, then moved into place) when the writer
first opens a new root, each episode's first ``add_frame`` opens a session with ``LeRobotDataset.resume``, ``save_episode`` saves and ``finalize()``s it (so every saved episode is complete on disk), and then
commits a journal (``meta/hemidiff_journal.json``, written atomically) listing the dataset's files and a copy of
``info.json``, ``stats.json`` and ``tasks.parquet``. Opening an existing root whose files differ from its journal
checks them: if any parquet file lacks its footer or the row counts disagree with ``info.json`` (a run killed
inside a save), it rolls back to the journal (files it does not list are deleted, the three metadata files
restored); a complete dataset (e.g. appended by another tool) is kept as it is. Each saved or discarded episode can carry an ``info`` dict (e.g. the seed) kept in the journal, so
a resumed run can skip what is already done; a saved episode's info is journaled before its save, so a run killed
between LeRobot's save and the commit still records it.

API: ``DemoWriter(root, repo_id, env)`` (features from the env's observation space, fps from its control rate),
``add_frame(obs, action, task)`` (a gym observation and the action taken from it), ``save_episode(info)``,
``discard_episode(info)``, ``add_file(rel, write)``, ``finalize()``; ``num_episodes``, ``saved_info``,
``discarded_info``. The key mapping of ``docs/interfaces.md`` is ``dataset_key`` (the LeRobot env config imports it),
applied by ``features_for(observation_space)`` and ``frame_from(obs, action, task)``. Nothing is ever pushed to the Hub.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from gym_bimanual.constants import STATE_NAMES
from lerobot.utils.constants import (
    ACTION,
    OBS_ENV_STATE,
    OBS_IMAGES,
    OBS_STATE,
    OBS_STR,
)

JOURNAL = "meta/hemidiff_journal.json"
"""Journal path inside the dataset root."""
SNAPSHOT_DIR = "meta/hemidiff_last_good"
"""Copies of the metadata files as of the last committed episode."""
SNAPSHOT_FILES = ("meta/info.json", "meta/stats.json", "meta/tasks.parquet")
JOINT_NAMES = list(STATE_NAMES)
"""Names of the 14 state / action dimensions (ALOHA layout)."""
RENAMED_KEYS = {"agent_pos": OBS_STATE, "environment_state": OBS_ENV_STATE}
"""Observation keys with dataset names of their own."""
NOT_SENSOR_KEYS = (*RENAMED_KEYS, "pixels")
"""Observation keys that are not sensor modalities; per-camera dicts other than ``pixels`` are not stored."""


def dataset_key(env_key: str) -> str:
    """The LeRobot dataset key of a ``gym_bimanual`` observation key (``docs/interfaces.md``): ``agent_pos`` ->
    ``observation.state``, ``environment_state`` -> ``observation.environment_state``, ``pixels/<cam>`` (LeRobot's
    flattened ``pixels[<cam>]``) -> ``observation.images.<cam>``, any other (sensor) key ``k`` -> ``observation.k``."""
    if env_key.startswith("pixels/"):
        return f"{OBS_IMAGES}.{env_key.removeprefix('pixels/')}"
    return RENAMED_KEYS.get(env_key, f"{OBS_STR}.{env_key}")


def features_for(observation_space) -> dict[str, dict]:
    """LeRobot feature spec for an env's ``gymnasium.spaces.Dict`` observation space (``docs/interfaces.md``)."""
    spaces = observation_space.spaces
    if "agent_pos" not in spaces:
        raise ValueError(f"observation space has no 'agent_pos'; keys: {sorted(spaces)}")
    dim = spaces["agent_pos"].shape[0]
    names = JOINT_NAMES if dim == len(JOINT_NAMES) else None
    features = {dataset_key("agent_pos"): {"dtype": "float32", "shape": (dim,), "names": names}}
    if "environment_state" in spaces:
        features[dataset_key("environment_state")] = {
            "dtype": "float32", "shape": spaces["environment_state"].shape, "names": names,
        }
    pixels = spaces["pixels"].spaces if "pixels" in spaces else {}
    for cam, space in pixels.items():
        features[dataset_key(f"pixels/{cam}")] = {
            "dtype": "image",
            "shape": space.shape,
            "names": ["height", "width", "channel"],
        }
    for key, space in spaces.items():
        if key not in NOT_SENSOR_KEYS and space.shape is not None:
            features[dataset_key(key)] = {
                "dtype": "float32",
                "shape": space.shape,
                "names": None,
            }
    features[ACTION] = {"dtype": "float32", "shape": (dim,), "names": names}
    return features


def frame_from(obs: dict, action: np.ndarray, task: str) -> dict[str, Any]:
    """One LeRobot frame (dataset keys) from a gym observation and the action taken from it."""
    frame: dict[str, Any] = {dataset_key("agent_pos"): np.asarray(obs["agent_pos"], dtype=np.float32)}
    if "environment_state" in obs:
        frame[dataset_key("environment_state")] = np.asarray(obs["environment_state"], dtype=np.float32)
    for cam, image in obs.get("pixels", {}).items():
        frame[dataset_key(f"pixels/{cam}")] = image
    for key, value in obs.items():
        if key not in NOT_SENSOR_KEYS and not isinstance(value, dict):
            frame[dataset_key(key)] = np.asarray(value, dtype=np.float32)
    frame[ACTION] = np.asarray(action, dtype=np.float32)
    frame["task"] = task
    return frame


def _comparable(features: dict) -> dict:
    return {k: {"dtype": v["dtype"], "shape": list(v["shape"])} for k, v in features.items()}


class DemoWriter:
    """Appends episodes of ``env`` to the LeRobot dataset at ``root`` (created empty if the root is new)."""

    def __init__(self, root: str | Path, repo_id: str, env, robot_type: str = "bimanual_vx300s"):
        self.root = Path(root)
        self.features = features_for(env.observation_space)
        self.fps = round(env.unwrapped.control_hz)
        self.repo_id = repo_id
        self.robot_type = robot_type
        self._dataset = None
        self._journal = {"total_episodes": 0, "files": [], "saved": [], "discarded": []}
        if (self.root / "meta" / "info.json").exists():
            self._open_existing()
        elif self.root.exists() and any(self.root.iterdir()):
            raise ValueError(f"{self.root} exists, is not empty and holds no LeRobot dataset")
        else:
            self._create()

    # ------------------------------------------------------------------------------------------------ state
    @property
    def num_episodes(self) -> int:
        """Episodes saved in the dataset."""
        return self._journal["total_episodes"]

    @property
    def saved_info(self) -> list[dict]:
        """The ``info`` of every saved episode, in episode order."""
        return list(self._journal["saved"])

    @property
    def discarded_info(self) -> list[dict]:
        """The ``info`` of every discarded episode."""
        return list(self._journal["discarded"])

    # ------------------------------------------------------------------------------------------------ writing
    def add_frame(self, obs: dict, action: np.ndarray, task: str) -> None:
        """Append one frame (an observation and the action taken from it) to the current episode."""
        if self._dataset is None:
            self._dataset = self._open_session()
        self._dataset.add_frame(frame_from(obs, action, task))

    def save_episode(self, info: dict | None = None) -> None:
        """Write the current episode, make it durable, and record ``info`` with it."""
        if self._dataset is None or not self._dataset.has_pending_frames():
            raise RuntimeError("save_episode() with no frames added since the last save or discard")
        # Journaled first: a run killed after LeRobot's save completes but before the commit keeps the info.
        self._journal["pending"] = dict(info or {})
        self._write_journal()
        self._dataset.save_episode()
        self._close_session()
        self._journal["saved"].append(self._journal.pop("pending"))
        self._commit()

    def discard_episode(self, info: dict | None = None) -> None:
        """Drop the current episode's frames (nothing is written); ``info`` is remembered as discarded."""
        if self._dataset is not None:
            self._dataset.clear_episode_buffer()
            self._close_session()
        self._journal["discarded"].append(dict(info or {}))
        self._commit()

    def add_file(self, rel: str, write: Callable[[Path], None]) -> None:
        """Add a file of the dataset's own at ``rel`` inside the root (``write(path)`` writes it; e.g. the DINO
        projection ``meta/dino_projection.safetensors``) and commit it, so a later roll-back keeps it."""
        write(self.root / rel)
        self._commit()

    def finalize(self) -> None:
        """Close the writer; an episode still being recorded is discarded (not saved)."""
        if self._dataset is not None:
            self._dataset.clear_episode_buffer()
            self._close_session()

    # ------------------------------------------------------------------------------------------------ internals
    def _create(self) -> None:
        """Create the empty dataset beside the root and move it into place, so a kill never leaves a root holding
        part of a dataset."""
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        staging = self.root.resolve().with_name(self.root.resolve().name + ".creating")
        shutil.rmtree(staging, ignore_errors=True)
        LeRobotDataset.create(
            self.repo_id,
            self.fps,
            self.features,
            root=staging,
            robot_type=self.robot_type,
            use_videos=False,
        ).finalize()
        os.replace(staging, self.root)  # the root is absent or an empty directory here
        self._commit()

    def _open_session(self):
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        return LeRobotDataset.resume(self.repo_id, root=self.root)

    def _close_session(self) -> None:
        self._dataset.finalize()
        self._dataset = None
        shutil.rmtree(self.root / "images", ignore_errors=True)

    def _dataset_files(self) -> list[str]:
        skip = (JOURNAL, SNAPSHOT_DIR)
        files = []
        for path in self.root.rglob("*"):
            rel = path.relative_to(self.root).as_posix()
            if path.is_file() and not rel.startswith(skip):
                files.append(rel)
        return sorted(files)

    def _commit(self) -> None:
        info = json.loads((self.root / "meta" / "info.json").read_text())
        self._journal["total_episodes"] = int(info["total_episodes"])
        self._journal["files"] = self._dataset_files()
        snapshot = self.root / SNAPSHOT_DIR
        snapshot.mkdir(parents=True, exist_ok=True)
        for rel in SNAPSHOT_FILES:
            if (self.root / rel).exists():
                shutil.copy2(self.root / rel, snapshot / Path(rel).name)
        self._write_journal()

    def _write_journal(self) -> None:
        tmp = self.root / (JOURNAL + ".tmp")
        tmp.write_text(json.dumps(self._journal, indent=1))
        os.replace(tmp, self.root / JOURNAL)

    def _open_existing(self) -> None:
        info = json.loads((self.root / "meta" / "info.json").read_text())
        if info["fps"] != self.fps:
            raise ValueError(f"{self.root} holds a dataset at {info['fps']} fps, not {self.fps}")
        stored = {k: v for k, v in info["features"].items() if k in self.features}
        if _comparable(stored) != _comparable(self.features) or set(self.features) - set(info["features"]):
            raise ValueError(
                f"{self.root} holds a dataset with different features: {sorted(info['features'])} "
                f"(wanted {sorted(self.features)}); use another --root or the same options"
            )
        journal_path = self.root / JOURNAL
        if journal_path.exists():
            self._journal = json.loads(journal_path.read_text())
            unchanged = self._dataset_files() == self._journal["files"]
            if unchanged and info["total_episodes"] == self._journal["total_episodes"]:
                self._journal.pop("pending", None)  # a save killed before it wrote anything
                return
            if not self._readable(info):
                self._journal.pop("pending", None)
                self._roll_back()
                return
        self._adopt(info)

    def _readable(self, info: dict) -> bool:
        """Whether every parquet file is complete and the row counts match ``info.json``."""
        import pyarrow.parquet as pq

        try:
            episodes = sum(pq.read_metadata(p).num_rows for p in (self.root / "meta" / "episodes").rglob("*.parquet"))
            frames = sum(pq.read_metadata(p).num_rows for p in (self.root / "data").rglob("*.parquet"))
        except (OSError, ValueError):  # pyarrow.ArrowInvalid (a ValueError) for a file without its footer
            return False
        return episodes == info["total_episodes"] and frames == info["total_frames"]

    def _adopt(self, info: dict) -> None:
        """Accept a complete dataset written without this journal: episodes of another tool get an empty info, the
        last one the journaled info of a save killed after it completed but before its commit."""
        adopted = [{} for _ in range(max(int(info["total_episodes"]) - len(self._journal["saved"]), 0))]
        pending = self._journal.pop("pending", None)
        if adopted and pending is not None:
            adopted[-1] = pending
        self._journal["saved"] += adopted
        self._commit()

    def _roll_back(self) -> None:
        keep = set(self._journal["files"])
        for rel in self._dataset_files():
            if rel not in keep:
                (self.root / rel).unlink()
        for rel in SNAPSHOT_FILES:
            copy = self.root / SNAPSHOT_DIR / Path(rel).name
            if copy.exists():
                shutil.copy2(copy, self.root / rel)
        shutil.rmtree(self.root / "images", ignore_errors=True)
