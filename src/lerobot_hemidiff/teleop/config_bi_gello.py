"""Configs of the GELLO leader teleoperators: `--teleop.type=gello` (one arm) and `--teleop.type=bi_gello` (ALOHA)."""

from dataclasses import dataclass, field

from gym_bimanual.constants import ARM_JOINT_NAMES, ARMS
from lerobot.teleoperators.config import TeleoperatorConfig

from .safety import DEFAULT_MAX_START_DELTA, DEFAULT_RAMP_STEPS

ARM_MOTOR_NAMES = (*ARM_JOINT_NAMES, "gripper")
"""One GELLO arm's servos in bus order: the six joints, then the gripper trigger."""

BIMANUAL_ACTION_NAMES = tuple(f"{side}_{motor}.pos" for side in ARMS for motor in ARM_MOTOR_NAMES)
"""`bi_gello` action keys in the ALOHA / `agent_pos` order `[L 6 joints, L gripper, R 6 joints, R gripper]`."""

ALOHA_START_POSE = (0.0, -0.96, 1.16, 0.0, -0.3, 0.0)
"""ALOHA's start pose of one arm (radians): the first calibration pose."""

SIGN_CHECK_POSE = (0.6, -0.4, 0.6, 0.6, 0.4, 0.6)
"""Second calibration pose (radians): every joint moved by >= 0.55 rad from the start pose, to find its sign."""


@dataclass
class GelloArmConfig:
    """Hardware and processing settings of one GELLO leader arm (7 Dynamixel XL330 servos, torque off)."""

    port: str
    """Serial port of the arm's U2D2 adapter, e.g. /dev/ttyUSB0 (find it with `lerobot-find-port`)."""
    motor_ids: list[int] = field(default_factory=lambda: [1, 2, 3, 4, 5, 6, 7])
    """Dynamixel ids of waist, shoulder, elbow, forearm_roll, wrist_angle, wrist_rotate and gripper."""
    motor_model: str = "xl330-m288"
    """Dynamixel model of every servo (a key of lerobot's Dynamixel tables)."""
    baudrate: int = 57_600
    """Bus baud rate (GELLO's servos ship at 57600)."""
    calibration_pose: list[float] = field(default_factory=lambda: list(ALOHA_START_POSE))
    """Known joint angles (rad) of the first calibration pose, held with the trigger released (open)."""
    sign_check_pose: list[float] = field(default_factory=lambda: list(SIGN_CHECK_POSE))
    """Known joint angles (rad) of the second calibration pose, held with the trigger squeezed (closed)."""
    calibration_tolerance: float = 0.35
    """How far (rad) the arm may be from a calibration pose before calibration is refused."""
    smoothing_alpha: float = 0.7
    """Exponential smoothing weight of the newest reading, in (0, 1]; 1 disables smoothing."""
    max_start_delta: float = DEFAULT_MAX_START_DELTA
    """Largest leader/follower joint difference (rad) at which teleoperation may start."""
    ramp_steps: int = DEFAULT_RAMP_STEPS
    """Control steps over which the command blends from the follower's pose to the leader's after the check."""

    def __post_init__(self) -> None:
        n = len(ARM_MOTOR_NAMES)
        if len(self.motor_ids) != n or len(set(self.motor_ids)) != n:
            raise ValueError(f"motor_ids must be {n} distinct ids ({', '.join(ARM_MOTOR_NAMES)}), got {self.motor_ids}")
        for name in ("calibration_pose", "sign_check_pose"):
            if len(getattr(self, name)) != len(ARM_JOINT_NAMES):
                raise ValueError(f"{name} must have {len(ARM_JOINT_NAMES)} joint angles, got {getattr(self, name)}")


@TeleoperatorConfig.register_subclass("gello")
@dataclass
class GelloConfig(TeleoperatorConfig, GelloArmConfig):
    """One GELLO leader arm; action keys `waist.pos` ... `wrist_rotate.pos` (rad) and `gripper.pos` (0 closed, 1 open)."""


@TeleoperatorConfig.register_subclass("bi_gello")
@dataclass
class BiGelloConfig(TeleoperatorConfig):
    """Two GELLO leader arms (ALOHA layout); calibration files `<id>_left.json` and `<id>_right.json`."""

    left_arm_config: GelloArmConfig
    """The left leader arm."""
    right_arm_config: GelloArmConfig
    """The right leader arm."""
