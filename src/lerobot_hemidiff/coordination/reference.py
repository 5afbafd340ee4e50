"""The demonstrations' reference relative pose ``Delta_ref`` (Sec. III-D), indexed by episode step.

For every step ``t`` of the longest demonstration, the reference pools the relative TCP poses
``T_L^-1 T_R`` of all episodes at steps ``t - W//2 .. t + W//2`` (a centred sliding window of
``W = coordination_window`` steps, truncated at the ends). An episode shorter than the longest one
holds its final pose for the remaining steps (a finished demonstration stays where it ended, as the
reference does past its end at inference). The translation is the arithmetic mean; the rotation is the
quaternion mean by the eigenvector method (the principal eigenvector of ``sum q q^T``), so it is always a
proper rotation. The same pooling gives the mean proprioception per step, used to match the
demonstration phase by nearest proprioception in ``proprio`` mode.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from pytorch_kinematics.transforms import matrix_to_quaternion, quaternion_to_matrix
from torch import nn

from .kinematics import BimanualKinematics


def sliding_window_mean(values: torch.Tensor, window: int) -> torch.Tensor:
    """Centred moving average over the first axis of ``(T, ...)``, truncated at both ends (odd ``window``)."""
    if window < 1 or window % 2 == 0:
        raise ValueError(f"the sliding window must be a positive odd number of steps, got {window}")
    flat = values.reshape(values.shape[0], -1).T.unsqueeze(0)  # (1, C, T)
    pooled = F.avg_pool1d(flat, kernel_size=window, stride=1, padding=window // 2, count_include_pad=False)
    return pooled.squeeze(0).T.reshape(values.shape)


def mean_rotation(quaternion_outer: torch.Tensor) -> torch.Tensor:
    """Rotation matrices ``(..., 3, 3)`` of the eigenvector-method quaternion means, from mean outer products
    ``E[q q^T]`` ``(..., 4, 4)``."""
    _, eigenvectors = torch.linalg.eigh(quaternion_outer.to(torch.float64))
    return quaternion_to_matrix(eigenvectors[..., :, -1]).to(torch.float32)


def _hold_to_length(episodes: Sequence[torch.Tensor], length: int) -> torch.Tensor:
    return torch.stack([torch.cat([e, e[-1:].expand(length - len(e), *e.shape[1:])]) for e in episodes])


def load_episodes(dataset: str | Path, action_key: str = "action", state_key: str = "observation.state") -> tuple[
    list[np.ndarray], list[np.ndarray]
]:
    """Per-episode ``(T_e, D)`` actions and states from a LeRobot (v3) dataset, read with ``datasets`` (only the
    two columns and the frame order; the data files are those the dataset's metadata names).

    Args:
        dataset: the dataset root, or a ``LeRobotDatasetMetadata`` / ``LeRobotDataset`` (its ``meta``).
        action_key, state_key: the features to read.
    Returns:
        ``(actions, states)``: lists in episode order, each episode's frames in ``frame_index`` order.
    """
    from datasets import Dataset
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata

    if isinstance(dataset, (str, Path)):
        root = Path(dataset)
        if not (root / "meta" / "info.json").is_file():
            raise FileNotFoundError(f"{root} is not a LeRobot dataset root (no meta/info.json)")
        meta = LeRobotDatasetMetadata(f"local/{root.name}", root=root)
    else:
        meta = getattr(dataset, "meta", dataset)
    missing = [k for k in (action_key, state_key) if k not in meta.features]
    if missing:
        raise KeyError(f"dataset {meta.root} has no feature(s) {missing}; it has {sorted(meta.features)}")
    files = sorted({str(meta.root / meta.get_data_file_path(e)) for e in range(meta.total_episodes)})
    if not files:
        raise ValueError(f"dataset {meta.root} has no episodes")
    table = Dataset.from_parquet(files, columns=[action_key, state_key, "episode_index", "frame_index"])
    table = table.with_format("numpy")
    episode, frame = table["episode_index"], table["frame_index"]
    order = np.lexsort((frame, episode))
    episode = episode[order]
    action = np.asarray(table[action_key], dtype=np.float32)[order]
    state = np.asarray(table[state_key], dtype=np.float32)[order]
    starts = np.flatnonzero(np.diff(episode, prepend=episode[0] - 1))
    return np.split(action, starts[1:]), np.split(state, starts[1:])


class DemonstrationReference(nn.Module):
    """Per-step reference relative pose (and mean proprioception) from demonstrations.

    Build one with :meth:`from_episodes`; an instance made with ``DemonstrationReference()`` is empty and
    takes its size from the checkpoint it loads (the buffers are resized on ``load_state_dict``).
    """

    _BUFFERS = ("translation", "rotation", "proprio")

    def __init__(
        self,
        translation: torch.Tensor | None = None,
        rotation: torch.Tensor | None = None,
        proprio: torch.Tensor | None = None,
    ):
        super().__init__()
        translation = torch.zeros(0, 3) if translation is None else translation
        rotation = torch.zeros(0, 3, 3) if rotation is None else rotation
        proprio = torch.zeros(0, 0) if proprio is None else proprio
        if not (len(translation) == len(rotation) == len(proprio)):
            raise ValueError(
                f"reference lengths differ: translation {len(translation)}, rotation {len(rotation)}, proprio {len(proprio)}"
            )
        self.register_buffer("translation", translation.to(torch.float32))
        self.register_buffer("rotation", rotation.to(torch.float32))
        self.register_buffer("proprio", proprio.to(torch.float32))

    @classmethod
    def from_episodes(
        cls,
        kinematics: BimanualKinematics,
        actions: Sequence[np.ndarray | torch.Tensor],
        states: Sequence[np.ndarray | torch.Tensor] | None = None,
        window: int = 5,
    ) -> DemonstrationReference:
        """Reference from per-episode joint actions ``(T_e, D)`` (unnormalised); ``states`` (same lengths) give
        the mean proprioception for ``proprio`` mode (the actions are used when ``None``)."""
        if len(actions) == 0:
            raise ValueError("no demonstration episodes given")
        actions = [torch.as_tensor(np.asarray(a), dtype=torch.float32) for a in actions]
        states = actions if states is None else [torch.as_tensor(np.asarray(s), dtype=torch.float32) for s in states]
        if len(states) != len(actions) or any(len(s) != len(a) for s, a in zip(states, actions)):
            raise ValueError("states must have one (T_e, D) array per episode, as long as its actions")
        empty = [i for i, a in enumerate(actions) if len(a) == 0]
        if empty:
            raise ValueError(f"episodes {empty} have no frames")
        length = max(len(a) for a in actions)
        with torch.no_grad():
            relative = _hold_to_length([kinematics.relative_pose(a) for a in actions], length)  # (N, T, 4, 4)
            quaternion = matrix_to_quaternion(relative[..., :3, :3]).to(torch.float64)
            outer = (quaternion.unsqueeze(-1) * quaternion.unsqueeze(-2)).mean(0)  # (T, 4, 4)
            translation = sliding_window_mean(relative[..., :3, 3].mean(0), window)
            rotation = mean_rotation(sliding_window_mean(outer, window))
            proprio = sliding_window_mean(_hold_to_length(states, length).mean(0), window)
        return cls(translation, rotation, proprio)

    def __len__(self) -> int:
        return len(self.translation)

    def _require_filled(self) -> None:
        if len(self) == 0:
            raise RuntimeError(
                "the demonstration reference is empty: build it with DemonstrationReference.from_episodes "
                "(training) or load a checkpoint that holds it"
            )

    def at_steps(self, steps: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Reference translation ``(..., 3)`` and rotation ``(..., 3, 3)`` at episode steps ``(...)``, clamped to
        the demonstrations' range (the last step is held past the end)."""
        self._require_filled()
        index = steps.to(device=self.translation.device, dtype=torch.long).clamp(0, len(self) - 1)
        return self.translation[index], self.rotation[index]

    def match_phase(self, proprio: torch.Tensor) -> torch.Tensor:
        """Episode step ``(B,)`` whose mean proprioception is nearest (Euclidean) to each of ``(B, D)``."""
        self._require_filled()
        if proprio.ndim != 2 or proprio.shape[-1] != self.proprio.shape[-1]:
            raise ValueError(
                f"proprioception must be (B, {self.proprio.shape[-1]}) like the demonstrations', got {tuple(proprio.shape)}"
            )
        return torch.cdist(proprio.to(self.proprio), self.proprio).argmin(-1)

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        for name in self._BUFFERS:
            saved = state_dict.get(prefix + name)
            if saved is not None:
                setattr(self, name, torch.empty(saved.shape, dtype=torch.float32, device=getattr(self, name).device))
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)
