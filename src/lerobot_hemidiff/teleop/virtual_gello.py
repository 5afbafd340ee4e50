"""A virtual bimanual GELLO: a real `BiGello` whose two servo buses are simulated.

The simulated operator `hold`s a 14-D pose (ALOHA layout); each arm's `VirtualGelloBus` turns it into the raw ticks a
physical leader would report (through a randomly "assembled" offset/sign per joint, 4096 ticks/rev quantisation,
Gaussian encoder noise and a reading latency of whole control steps). The `BiGello` then calibrates from known
poses, maps the gripper, smooths and runs the start-up safety check exactly as on hardware.
"""

import collections
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .bi_gello import BiGello
from .calibration import OFFSET_STEP, GelloCalibration
from .config_bi_gello import ARM_MOTOR_NAMES, BiGelloConfig, GelloArmConfig
from .safety import DEFAULT_MAX_START_DELTA


@dataclass
class VirtualGelloConfig:
    """How the simulated leader distorts the operator's intended pose, and the leader's processing settings."""

    latency_steps: int = 1
    """Control steps between the operator reaching a pose and the servos reporting it."""
    noise_ticks: float = 1.0
    """Standard deviation of the Gaussian encoder noise, in ticks (1 tick = 2*pi/4096 rad)."""
    smoothing_alpha: float = 0.7
    """Exponential smoothing weight of the newest reading, in (0, 1]; 1 disables smoothing."""
    max_start_delta: float = DEFAULT_MAX_START_DELTA
    """Largest leader/follower joint difference (rad) at which an episode may start."""
    ramp_steps: int = 5
    """Control steps over which the command blends from the follower's pose to the leader's."""
    seed: int = 0
    """Seed of the simulated assembly (offsets, signs, gripper range) and of the encoder noise."""

    def __post_init__(self) -> None:
        if self.latency_steps < 0 or self.noise_ticks < 0:
            raise ValueError(
                f"latency_steps and noise_ticks must be >= 0, got {self.latency_steps} and {self.noise_ticks}"
            )


def random_assembly(rng: np.random.Generator, num_joints: int = 6) -> GelloCalibration:
    """A plausible physical build: offsets in k*pi/2 (|k| <= 4), random signs, a 600-900 tick gripper travel."""
    closed = int(rng.integers(1500, 2500))
    travel = int(rng.integers(600, 900)) * int(rng.choice([-1, 1]))
    return GelloCalibration(
        offsets=rng.integers(-4, 5, num_joints) * OFFSET_STEP,
        signs=rng.choice([-1.0, 1.0], num_joints),
        gripper_closed_ticks=closed,
        gripper_open_ticks=closed + travel,
    )


class VirtualGelloBus:
    """Stands in for one arm's `DynamixelMotorsBus` (the calls `Gello` makes), reading a simulated leader arm."""

    def __init__(self, assembly: GelloCalibration, latency_steps: int, noise_ticks: float, rng: np.random.Generator):
        self.assembly = assembly
        self.noise_ticks = noise_ticks
        self.rng = rng
        self.motors = dict.fromkeys(ARM_MOTOR_NAMES)
        self.registers: dict[tuple[str, str], int] = {}
        self._poses: collections.deque[np.ndarray] = collections.deque(maxlen=latency_steps + 1)
        self._connected = False

    @property
    def is_connected(self) -> bool:
        return self._connected

    def connect(self) -> None:
        self._connected = True

    def disconnect(self, disable_torque: bool = True) -> None:
        self._connected = False

    def disable_torque(self) -> None:
        self.registers.update({("Torque_Enable", m): 0 for m in self.motors})

    def write(self, data_name: str, motor: str, value: int) -> None:
        self.registers[(data_name, motor)] = value

    def hold(self, positions: np.ndarray, settle: bool = False) -> None:
        """The operator moves the leader to `positions` (6 joint angles, gripper in [0, 1]).

        With `settle` the arm is held there long enough for the latency to pass (as during calibration).
        """
        positions = np.asarray(positions, dtype=np.float64)
        if positions.shape != (len(self.motors),):
            raise ValueError(f"a GELLO arm pose has {len(self.motors)} values, got shape {positions.shape}")
        for _ in range(self._poses.maxlen if settle else 1):
            self._poses.append(positions)

    def sync_read(self, data_name: str, normalize: bool = True) -> dict[str, int]:
        if data_name != "Present_Position" or normalize:
            raise ValueError("a virtual GELLO bus only serves raw Present_Position reads (normalize=False)")
        if not self._poses:
            raise RuntimeError("the virtual operator has not put the leader in any pose yet: call hold() first")
        ticks = self.assembly.ticks(self._poses[0])
        if self.noise_ticks > 0:
            ticks = ticks + np.rint(self.rng.normal(0.0, self.noise_ticks, ticks.shape)).astype(np.int64)
        return {m: int(t) for m, t in zip(self.motors, ticks, strict=True)}


class VirtualGello:
    """A simulated bimanual GELLO: `teleop` is a `BiGello` on two `VirtualGelloBus`; `hold(q14)` moves its arms."""

    def __init__(self, config: VirtualGelloConfig, calibration_dir: Path):
        rng = np.random.default_rng(config.seed)
        self.buses = [
            VirtualGelloBus(random_assembly(rng), config.latency_steps, config.noise_ticks, rng) for _ in range(2)
        ]
        arm = GelloArmConfig(
            port="virtual",
            smoothing_alpha=config.smoothing_alpha,
            max_start_delta=config.max_start_delta,
            ramp_steps=config.ramp_steps,
        )
        teleop_config = BiGelloConfig(
            id=f"virtual_{config.seed}", calibration_dir=Path(calibration_dir), left_arm_config=arm, right_arm_config=arm
        )
        self.teleop = BiGello(teleop_config, left_bus=self.buses[0], right_bus=self.buses[1])

    def hold(self, pose: np.ndarray, settle: bool = False) -> None:
        """The operator moves both leader arms to the 14-D `pose` `[L 6, L grip, R 6, R grip]`."""
        pose = np.asarray(pose, dtype=np.float64)
        if pose.shape != (2 * len(ARM_MOTOR_NAMES),):
            raise ValueError(f"a bimanual pose has {2 * len(ARM_MOTOR_NAMES)} values, got shape {pose.shape}")
        half = len(ARM_MOTOR_NAMES)
        self.buses[0].hold(pose[:half], settle)
        self.buses[1].hold(pose[half:], settle)

    def connect_and_calibrate(self) -> None:
        """Connect, then calibrate each arm by holding it in the two calibration poses when prompted."""
        self.teleop.connect(calibrate=False)
        for arm, bus in zip((self.teleop.left_arm, self.teleop.right_arm), self.buses, strict=True):
            poses = iter([[*arm.config.calibration_pose, 1.0], [*arm.config.sign_check_pose, 0.0]])
            arm.calibrate(prompt=lambda _msg, bus=bus, poses=poses: bus.hold(next(poses), settle=True))
