"""Coordination guidance without a dataset, for the benchmarks that time it in isolation (coordination's `fk` and
`synthetic` stages, latency's guided variants): the packaged robot's kinematics, and the energy and reference that
synthetic joint trajectories give (the energy's normalisation bounds are their range)."""

from __future__ import annotations

import numpy as np
import torch

from lerobot_hemidiff.coordination import (
    DEFAULT_LEFT_ARM,
    DEFAULT_RIGHT_ARM,
    BimanualKinematics,
    CoordinationEnergy,
    DemonstrationReference,
    load_robot_description,
)


def kinematics() -> BimanualKinematics:
    """Both arms of the packaged gym_bimanual ALOHA description."""
    return BimanualKinematics(load_robot_description(None), DEFAULT_LEFT_ARM, DEFAULT_RIGHT_ARM)


def energy_and_reference(kin: BimanualKinematics, demos: list[np.ndarray]
                         ) -> tuple[CoordinationEnergy, DemonstrationReference]:
    """The coordination energy bounded by the demos' joint range, and their time-indexed reference pose."""
    stacked = np.concatenate(demos)
    energy = CoordinationEnergy(kin, torch.from_numpy(stacked.min(0)), torch.from_numpy(stacked.max(0)))
    return energy, DemonstrationReference.from_episodes(kin, demos)
