"""Per-point semantic channels from MuJoCo segmentation: the simulation stand-in for DINO point features.

HemiDiff's "DINO" modality projects 3 PCA channels of DINOv2 patch features onto each point. Here a point's
channels are a fixed embedding of the object class its pixel belongs to (segmentation gives the geom; the
class is the geom's root body): the static scene (table, floor), the robot's arm bases (each arm is its own root
body), and every task object (each free body is its own root). The embedding is a deterministic function of the
class's name (a 3-vector in [-1, 1] seeded by its CRC-32), so the same object has the same features in every
task and episode. It carries object identity the way DINO features would, but none of their appearance detail.
"""

from __future__ import annotations

import zlib

import mujoco
import numpy as np

SEMANTIC_CHANNELS = 3
"""K: semantic channels per point (DINO-PCA-sized)."""


def class_embedding(name: str) -> np.ndarray:
    """The fixed (K,) float32 embedding of a class name."""
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    return rng.uniform(-1.0, 1.0, SEMANTIC_CHANNELS).astype(np.float32)


class SemanticLabeler:
    """Maps segmentation geom ids to per-point semantic channels for one model."""

    def __init__(self, model: mujoco.MjModel):
        root_names = [
            model.body(int(model.body_rootid[model.geom_bodyid[g]])).name or "world" for g in range(model.ngeom)
        ]
        self.class_names = sorted(set(root_names))
        """Class names present in the model (root bodies; the static scene is ``world``)."""
        embeddings = {name: class_embedding(name) for name in self.class_names}
        # Row g = embedding of geom g; the last row (index -1) is for pixels that hit no geom.
        self._table = np.zeros((model.ngeom + 1, SEMANTIC_CHANNELS), dtype=np.float32)
        for g, name in enumerate(root_names):
            self._table[g] = embeddings[name]

    def channels(self, geom_ids: np.ndarray) -> np.ndarray:
        """(M, K) float32 semantic channels for (M,) segmentation geom ids (-1: no geom -> zeros)."""
        return self._table[np.asarray(geom_ids)]
