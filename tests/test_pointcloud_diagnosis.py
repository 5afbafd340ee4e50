"""benchmarks.pointcloud_diagnosis: the cloud's make-up is counted on the right parts of the scene, and the few-shot
localisation error is the RMSE in millimetres of what the encoder learned."""

from __future__ import annotations

import numpy as np
import torch
from gym_bimanual.tasks.lift_tray import PLATE_HALF, POST_X

from benchmarks import pointcloud_diagnosis as diagnosis


def turned(points: np.ndarray, yaw: float, centre: np.ndarray) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return points @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]).T + centre


def test_make_up_counts_table_tray_and_posts_in_the_trays_own_frame():
    local = np.array(
        [[0.3, 0.2, 0.001 * i - 2 * PLATE_HALF[2]] for i in range(4)]  # the table top, away from the tray
        + [[0.05, 0.02 * i, 0.0] for i in range(-2, 3)]  # the plate's top face
        + [[-POST_X, 0.0, 0.04], [POST_X, 0.005, 0.06], [POST_X, -0.005, 0.02]]  # the two posts
        + [[0.0, 0.0, 0.3], [0.0, 0.0, 0.3]]  # a repeated point above the tray (an arm)
    )
    yaw, centre = 0.3, np.array([0.02, -0.03, PLATE_HALF[2]])
    pose = np.array([*centre, np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
    counts = diagnosis.make_up(turned(local, yaw, centre)[None], pose[None])
    assert counts == {"distinct": 13.0, "table_top": 4.0, "tray": 8.0, "posts": 3.0}


def test_localisation_error_is_the_test_rmse_in_millimetres_of_a_learnable_map():
    torch.manual_seed(0)
    x = torch.rand(64, 3)
    y = (x[:, :2] * 0.05).numpy()  # metres

    class Identity(torch.nn.Module):
        output_dim = 3

        def forward(self, v):
            return v

    error = diagnosis.localisation_error_mm(Identity(), x[:32], torch.tensor(y[:32]), x[32:], torch.tensor(y[32:]),
                                            steps=2000, lr=1e-2)
    assert error < 0.5  # a linear map is learned almost exactly
    spread = float(np.sqrt(((y[32:] - y[:32].mean(0)) ** 2).mean())) * 1000
    untrained = diagnosis.localisation_error_mm(Identity(), x[:32], torch.tensor(y[:32]), x[32:],
                                                torch.tensor(y[32:]), steps=0, lr=1e-2)
    assert untrained > 0.5 * spread


def test_phase_make_up_counts_every_frame_of_a_demo_once_in_the_phase_it_is_acted_on(monkeypatch):
    monkeypatch.setattr(diagnosis, "PHASE_SETTINGS", {"top, 48x64": ((48, 64), ("top",))})
    rows = diagnosis.phase_make_up(1)
    assert [r["phase"] for r in rows] == ["approach", "descend", "grasp", "lift"]
    assert all(r["setting"] == "top, 48x64" and r["frames"] > 0 and 0 < r["posts"] <= r["tray"] for r in rows)
