"""GELLO leader arms as LeRobot teleoperators, read through lerobot's `DynamixelMotorsBus` (torque off).

`dynamixel-sdk` is imported only when a real bus is created in `connect()`, so importing this module never needs it.
"""

import logging
from collections.abc import Callable
from functools import cached_property
from typing import Any

import numpy as np
from lerobot.teleoperators.teleoperator import Teleoperator
from lerobot.utils.bimanual import BimanualMixin
from lerobot.utils.decorators import check_if_already_connected, check_if_not_connected

from .calibration import GelloCalibration
from .config_bi_gello import (
    ARM_JOINT_NAMES,
    ARM_MOTOR_NAMES,
    BiGelloConfig,
    GelloArmConfig,
    GelloConfig,
)
from .safety import LeaderFollowerMismatchError, StartRamp, check_alignment
from .smoothing import ExponentialSmoother

logger = logging.getLogger(__name__)


def make_dynamixel_bus(config: GelloArmConfig) -> Any:
    """A `DynamixelMotorsBus` for one GELLO arm at the configured baud rate (not yet connected)."""
    from lerobot.motors import Motor, MotorNormMode
    from lerobot.motors.dynamixel import DynamixelMotorsBus

    motors = {
        name: Motor(motor_id, config.motor_model, MotorNormMode.DEGREES)
        for name, motor_id in zip(ARM_MOTOR_NAMES, config.motor_ids, strict=True)
    }
    bus = DynamixelMotorsBus(port=config.port, motors=motors)
    bus.port_handler.baudrate = config.baudrate  # openPort() applies it before the handshake
    return bus


class Gello(Teleoperator):
    """One GELLO leader arm. Actions: six joint angles (rad) and the gripper in [0 (closed), 1 (open)].

    `bus` replaces the Dynamixel bus (a simulated leader passes its own); by default one is made on `connect()`.
    """

    config_class = GelloConfig
    name = "gello"

    def __init__(self, config: GelloConfig, bus: Any | None = None):
        super().__init__(config)
        self.config = config
        self.bus = bus
        self.smoother = ExponentialSmoother(config.smoothing_alpha)
        self.ramp: StartRamp | None = None

    @property
    def action_features(self) -> dict[str, type]:
        return {f"{motor}.pos": float for motor in ARM_MOTOR_NAMES}

    @property
    def feedback_features(self) -> dict[str, type]:
        """The follower's positions, same keys as the actions: `send_feedback` runs the start-up safety check."""
        return self.action_features

    @property
    def is_connected(self) -> bool:
        return self.bus is not None and self.bus.is_connected

    @property
    def is_calibrated(self) -> bool:
        return all(
            name in self.calibration and self.calibration[name].id == motor_id
            for name, motor_id in zip(ARM_MOTOR_NAMES, self.config.motor_ids, strict=True)
        )

    @cached_property
    def _joint_calibration(self) -> GelloCalibration:
        return GelloCalibration.from_motor_calibration(self.calibration, list(ARM_MOTOR_NAMES))

    @check_if_already_connected
    def connect(self, calibrate: bool = True) -> None:
        if self.bus is None:
            self.bus = make_dynamixel_bus(self.config)
        self.bus.connect()
        self.configure()
        if not self.is_calibrated and calibrate:
            logger.info(f"No calibration for {self} in {self.calibration_fpath}: calibrating.")
            self.calibrate()
        logger.info(f"{self} connected.")

    def configure(self) -> None:
        """Torque off everywhere and extended-position mode, so readings stay continuous past one turn."""
        from lerobot.motors.dynamixel import OperatingMode

        self.bus.disable_torque()
        for motor in ARM_MOTOR_NAMES:
            self.bus.write("Operating_Mode", motor, OperatingMode.EXTENDED_POSITION.value)

    def read_ticks(self) -> np.ndarray:
        """Raw multi-turn Present_Position of the seven servos, in bus order."""
        raw = self.bus.sync_read("Present_Position", normalize=False)
        return np.array([raw[motor] for motor in ARM_MOTOR_NAMES], dtype=np.int64)

    def calibrate(self, prompt: Callable[[str], object] = input) -> None:
        """Fit offsets, signs and gripper range from two known poses; save them to `self.calibration_fpath`."""
        prompt(
            f"Put {self} in the calibration pose {self.config.calibration_pose} (rad) with the gripper trigger "
            "released, then press ENTER."
        )
        ticks_a = self.read_ticks()
        prompt(
            f"Put {self} in the sign-check pose {self.config.sign_check_pose} (rad) with the gripper trigger "
            "squeezed shut, then press ENTER."
        )
        ticks_b = self.read_ticks()
        fitted = GelloCalibration.fit(
            ticks_a,
            ticks_b,
            self.config.calibration_pose,
            self.config.sign_check_pose,
            list(ARM_JOINT_NAMES),
            self.config.calibration_tolerance,
        )
        self.calibration = fitted.to_motor_calibration(list(ARM_MOTOR_NAMES), list(self.config.motor_ids))
        self.__dict__.pop("_joint_calibration", None)
        self._save_calibration()
        logger.info(f"Calibration of {self} saved to {self.calibration_fpath}")

    def _read_positions(self) -> np.ndarray:
        if not self.is_calibrated:
            raise RuntimeError(f"{self} is not calibrated: run `calibrate()` (or lerobot-calibrate) first.")
        return self._joint_calibration.positions(self.read_ticks())

    def _as_action(self, positions: np.ndarray) -> dict[str, float]:
        return {f"{motor}.pos": float(v) for motor, v in zip(ARM_MOTOR_NAMES, positions, strict=True)}

    @check_if_not_connected
    def get_action(self) -> dict[str, float]:
        positions = self.smoother(self._read_positions())
        if self.ramp is not None:
            positions = self.ramp(positions)
        return self._as_action(positions)

    @check_if_not_connected
    def send_feedback(self, feedback: dict[str, float]) -> None:
        """Start-up safety: given the follower's positions, refuse a mismatch > `max_start_delta`, then ramp.

        Raises `LeaderFollowerMismatchError` naming the joints that are too far apart.
        """
        self.smoother.reset()
        leader = self._as_action(self.smoother(self._read_positions()))
        check_alignment(leader, feedback, self.config.max_start_delta)
        follower = np.array([feedback[key] for key in self.action_features], dtype=np.float64)
        self.ramp = StartRamp(follower, self.config.ramp_steps)

    @check_if_not_connected
    def disconnect(self) -> None:
        self.bus.disconnect(disable_torque=False)
        logger.info(f"{self} disconnected.")


class BiGello(BimanualMixin, Teleoperator):
    """Two GELLO leader arms; action keys `left_<motor>.pos` then `right_<motor>.pos` (`BIMANUAL_ACTION_NAMES`)."""

    config_class = BiGelloConfig
    name = "bi_gello"

    def __init__(self, config: BiGelloConfig, left_bus: Any | None = None, right_bus: Any | None = None):
        super().__init__(config)
        self.config = config
        self.left_arm = Gello(self._arm_config(config.left_arm_config, "left"), bus=left_bus)
        self.right_arm = Gello(self._arm_config(config.right_arm_config, "right"), bus=right_bus)

    def _arm_config(self, arm: GelloArmConfig, side: str) -> GelloConfig:
        return GelloConfig(
            id=f"{self.config.id}_{side}" if self.config.id else None,
            calibration_dir=self.config.calibration_dir,
            **vars(arm),
        )

    @cached_property
    def action_features(self) -> dict[str, type]:
        return {
            **{f"left_{k}": v for k, v in self.left_arm.action_features.items()},
            **{f"right_{k}": v for k, v in self.right_arm.action_features.items()},
        }

    @cached_property
    def feedback_features(self) -> dict[str, type]:
        return self.action_features

    @check_if_not_connected
    def get_action(self) -> dict[str, float]:
        return {
            **{f"left_{k}": v for k, v in self.left_arm.get_action().items()},
            **{f"right_{k}": v for k, v in self.right_arm.get_action().items()},
        }

    @check_if_not_connected
    def send_feedback(self, feedback: dict[str, float]) -> None:
        """Start-up safety check of both arms against the follower's `left_*` / `right_*` positions."""
        errors = []
        for side, arm in (("left", self.left_arm), ("right", self.right_arm)):
            prefix = f"{side}_"
            try:
                arm.send_feedback({k.removeprefix(prefix): v for k, v in feedback.items() if k.startswith(prefix)})
            except LeaderFollowerMismatchError as error:
                errors.append(f"{side} arm: {error}")
        if errors:
            raise LeaderFollowerMismatchError(" ".join(errors))
