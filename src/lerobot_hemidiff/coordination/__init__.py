"""The coordination energy expert: differentiable FK of both arms, the demonstrations' reference relative
pose, the energy (Eq. 8) and its guidance of the reverse diffusion (Eq. 9-11)."""

from .energy import CoordinationEnergy, relative_pose_errors, rotation_angle
from .guidance import ChunkGuide, CoordinationGuidance, GuidanceRecord
from .kinematics import (
    DEFAULT_LEFT_ARM,
    DEFAULT_RIGHT_ARM,
    DEFAULT_ROBOT,
    DEFAULT_ROBOT_DESCRIPTION,
    ROBOTS,
    ArmChain,
    BimanualKinematics,
    PackagedRobot,
    RobotDescriptionMismatchError,
    description_fingerprint,
    kinematic_mjcf,
    load_robot_description,
    robot_chains,
)
from .reference import (
    DemonstrationReference,
    load_episodes,
    mean_rotation,
    sliding_window_mean,
)

__all__ = [
    "DEFAULT_LEFT_ARM",
    "DEFAULT_RIGHT_ARM",
    "DEFAULT_ROBOT",
    "DEFAULT_ROBOT_DESCRIPTION",
    "ROBOTS",
    "ArmChain",
    "BimanualKinematics",
    "ChunkGuide",
    "CoordinationEnergy",
    "CoordinationGuidance",
    "DemonstrationReference",
    "GuidanceRecord",
    "PackagedRobot",
    "RobotDescriptionMismatchError",
    "description_fingerprint",
    "kinematic_mjcf",
    "load_episodes",
    "load_robot_description",
    "mean_rotation",
    "relative_pose_errors",
    "robot_chains",
    "rotation_angle",
    "sliding_window_mean",
]
