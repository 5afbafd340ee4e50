"""GELLO leader teleoperation: importing this registers `--teleop.type=gello` and `--teleop.type=bi_gello`.

Light on purpose: `dynamixel-sdk` is needed only when a leader connects to real hardware.
"""

from .bi_gello import BiGello, Gello
from .config_bi_gello import (
    ARM_JOINT_NAMES,
    ARM_MOTOR_NAMES,
    BIMANUAL_ACTION_NAMES,
    BiGelloConfig,
    GelloArmConfig,
    GelloConfig,
)
from .safety import LeaderFollowerMismatchError

__all__ = [
    "ARM_JOINT_NAMES",
    "ARM_MOTOR_NAMES",
    "BIMANUAL_ACTION_NAMES",
    "BiGello",
    "BiGelloConfig",
    "Gello",
    "GelloArmConfig",
    "GelloConfig",
    "LeaderFollowerMismatchError",
]
