"""A tiny multimodal LeRobotDataset (images, point cloud, tactile, state, action) written to a temp folder."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset

FEATURES = {
    "observation.state": {"dtype": "float32", "shape": (14,), "names": None},
    "observation.images.top": {"dtype": "image", "shape": (64, 64, 3), "names": ["height", "width", "channels"]},
    "observation.pointcloud": {"dtype": "float32", "shape": (32, 6), "names": None},
    "observation.tactile": {"dtype": "float32", "shape": (16, 16, 4), "names": None},
    "action": {"dtype": "float32", "shape": (14,), "names": None},
}


def write_tiny_dataset(
    root: Path, episodes: int = 2, frames: int = 20, seed: int = 0, home=None, keys: tuple[str, ...] = tuple(FEATURES)
) -> Path:
    """Smooth random trajectories (around `home` joints if given) of the features `keys`; returns the dataset root."""
    features = {key: FEATURES[key] for key in keys}
    dataset = LeRobotDataset.create(repo_id="local/tiny", fps=10, features=features, root=root, use_videos=False)
    rng = np.random.default_rng(seed)
    for _ in range(episodes):
        start, velocity = rng.uniform(-1, 1, 14), rng.uniform(-0.05, 0.05, 14)
        if home is not None:
            start = home + 0.1 * start
        for i in range(frames):
            joints = (start + velocity * i).astype(np.float32)
            frame = {
                "observation.state": joints,
                "observation.images.top": rng.integers(0, 255, (64, 64, 3), dtype=np.uint8),
                "observation.pointcloud": rng.standard_normal((32, 6)).astype(np.float32),
                "observation.tactile": rng.random((16, 16, 4)).astype(np.float32),
                "action": joints + velocity.astype(np.float32),
                "task": "lift the tray",
            }  # every key is drawn, kept or not, so that a dataset's values do not depend on `keys`
            dataset.add_frame({key: value for key, value in frame.items() if key in features or key == "task"})
        dataset.save_episode()
    dataset.finalize()
    return root
