"""Fixtures: the packaged robot's kinematics and the Cartesian test robot's."""

import pytest
from coordination_helpers import CARTESIAN_LEFT, CARTESIAN_MJCF, CARTESIAN_RIGHT

from lerobot_hemidiff.coordination import (
    DEFAULT_LEFT_ARM,
    DEFAULT_RIGHT_ARM,
    BimanualKinematics,
    load_robot_description,
)


@pytest.fixture(scope="session")
def robot_kinematics() -> BimanualKinematics:
    return BimanualKinematics(load_robot_description(None), DEFAULT_LEFT_ARM, DEFAULT_RIGHT_ARM)


@pytest.fixture(scope="session")
def cartesian_kinematics() -> BimanualKinematics:
    return BimanualKinematics(CARTESIAN_MJCF, CARTESIAN_LEFT, CARTESIAN_RIGHT)
