"""Sensors of the gym_bimanual suite: RGB(-D) cameras, fused point cloud, fingertip tactile pads and semantic
points (see ``suite.py`` for the interface the base environment uses)."""

from gym_bimanual.sensors.suite import (
    MODALITIES,
    SensorConfig,
    SensorSuite,
    observation_space,
)

__all__ = ["MODALITIES", "SensorConfig", "SensorSuite", "observation_space"]
