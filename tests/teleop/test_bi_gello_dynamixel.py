"""The real `DynamixelMotorsBus` path of `bi_gello`, against fake XL330 servos behind a pseudo-terminal."""

import sys
from pathlib import Path

import bounded
import numpy as np
import pytest

pytest.importorskip("dynamixel_sdk")

from fake_dynamixel import FakeDynamixelPort, allow_for_a_loaded_machine
from gym_bimanual.robot import HOME_QPOS  # the follower's reset pose

from lerobot_hemidiff.teleop import (
    BIMANUAL_ACTION_NAMES,
    BiGello,
    BiGelloConfig,
    GelloArmConfig,
    LeaderFollowerMismatchError,
)
from lerobot_hemidiff.teleop.calibration import GelloCalibration
from lerobot_hemidiff.teleop.config_bi_gello import ALOHA_START_POSE, SIGN_CHECK_POSE

BUILDS = {  # how each fake leader is "assembled": the calibration must find these
    "left": GelloCalibration(np.array([0, 1, -1, 2, 0, 3]) * np.pi / 2, [1, -1, 1, 1, -1, 1], 2000, 2800),
    "right": GelloCalibration(np.array([4, 0, 1, -2, 1, 0]) * np.pi / 2, [-1, 1, -1, 1, 1, -1], 3100, 2300),
}


@pytest.fixture
def ports(monkeypatch):
    allow_for_a_loaded_machine(monkeypatch)
    made = {side: FakeDynamixelPort({i: "xl330-m288" for i in range(1, 8)}) for side in BUILDS}
    yield made
    for port in made.values():
        port.close()


def put_arm(port: FakeDynamixelPort, build: GelloCalibration, pose) -> None:
    for servo_id, ticks in enumerate(build.ticks(pose), start=1):
        port.set_register(servo_id, "Present_Position", int(ticks))


def put(ports, pose14) -> None:
    put_arm(ports["left"], BUILDS["left"], pose14[:7])
    put_arm(ports["right"], BUILDS["right"], pose14[7:])


def make_leader(ports, tmp_path: Path) -> BiGello:
    config = BiGelloConfig(
        id="lab",
        calibration_dir=tmp_path,
        left_arm_config=GelloArmConfig(port=ports["left"].path, smoothing_alpha=1.0, ramp_steps=4),
        right_arm_config=GelloArmConfig(port=ports["right"].path, smoothing_alpha=1.0, ramp_steps=4),
    )
    return BiGello(config)


def calibrate_by_hand(leader: BiGello, ports) -> None:
    """What the user does at the two prompts of each arm: hold pose A (trigger open), then pose B (closed)."""
    for side, arm in (("left", leader.left_arm), ("right", leader.right_arm)):
        poses = iter([[*ALOHA_START_POSE, 1.0], [*SIGN_CHECK_POSE, 0.0]])
        arm.calibrate(prompt=lambda _m, side=side, poses=poses: put_arm(ports[side], BUILDS[side], next(poses)))


def test_reads_the_fake_bus_and_produces_documented_action_keys(ports, tmp_path):
    put(ports, np.zeros(14))
    leader = make_leader(ports, tmp_path)
    leader.connect(calibrate=False)
    try:
        for port in ports.values():  # torque off, extended position mode, on every servo
            assert all(port.get_register(i, "Torque_Enable") == 0 for i in range(1, 8))
            assert all(port.get_register(i, "Operating_Mode") == 4 for i in range(1, 8))
        assert not leader.is_calibrated
        calibrate_by_hand(leader, ports)
        assert leader.is_calibrated
        assert (tmp_path / "lab_left.json").is_file() and (tmp_path / "lab_right.json").is_file()

        pose = np.array([0.2, -0.5, 0.9, 0.1, -0.4, 0.3, 0.25, -0.3, -1.0, 1.2, -0.2, 0.5, -0.1, 0.8])
        put(ports, pose)
        action = leader.get_action()
        assert tuple(action) == BIMANUAL_ACTION_NAMES
        assert list(action)[:3] == ["left_waist.pos", "left_shoulder.pos", "left_elbow.pos"]
        np.testing.assert_allclose(list(action.values()), pose, atol=2e-3)  # 1 tick = 1.5e-3 rad
    finally:
        leader.disconnect()

    # a new session loads the saved calibration and does not ask again
    again = make_leader(ports, tmp_path)
    again.connect(calibrate=True)  # would call input() if it were not calibrated
    try:
        assert again.is_calibrated
        np.testing.assert_allclose(list(again.get_action().values()), pose, atol=2e-3)
    finally:
        again.disconnect()


def test_safety_check_refuses_large_mismatch_then_ramps(ports, tmp_path):
    leader = make_leader(ports, tmp_path)
    leader.connect(calibrate=False)
    try:
        calibrate_by_hand(leader, ports)
        pose = np.array([*ALOHA_START_POSE, 1.0, *ALOHA_START_POSE, 1.0])
        put(ports, pose)
        follower = dict(zip(BIMANUAL_ACTION_NAMES, pose, strict=True))
        far = {**follower, "right_elbow.pos": follower["right_elbow.pos"] - 1.0}
        with pytest.raises(LeaderFollowerMismatchError, match=r"right arm: .* elbow.pos off by \+1.00 rad"):
            leader.send_feedback(far)

        near = {k: v - 0.4 for k, v in follower.items()}
        leader.send_feedback(near)
        first = np.array(list(leader.get_action().values()))
        np.testing.assert_allclose(first, pose - 0.4 * 0.75, atol=2e-3)  # 1/4 of the way from follower to leader
        for _ in range(3):
            last = np.array(list(leader.get_action().values()))
        np.testing.assert_allclose(last, pose, atol=2e-3)
    finally:
        leader.disconnect()


def test_import_is_light_without_dynamixel_sdk():
    code = (
        "import sys; sys.modules['dynamixel_sdk'] = None\n"
        "import lerobot_hemidiff.teleop\n"
        "from lerobot.teleoperators.config import TeleoperatorConfig\n"
        "assert TeleoperatorConfig.get_choice_class('bi_gello').__name__ == 'BiGelloConfig'\n"
        "print('ok')\n"
    )
    out = bounded.run([sys.executable, "-c", code], timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


class MoveLeaderOnRetry:
    """Controls for the recorder: start (refused: leader far away), then match the follower and start again."""

    def __init__(self, ports):
        self.ports = ports
        self.script = ["start", "start", None, None, None, "save"]

    def poll(self, recording: bool):
        if not self.script:
            return None if recording else "quit"
        command = self.script.pop(0)
        if command == "start" and len(self.script) == 4:  # the retry: the operator moved the leader first
            put(self.ports, HOME_QPOS)
        return command


def test_recorder_on_bi_gello_refuses_a_far_start_then_records(ports, tmp_path, capsys):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_hemidiff.workflows.record import RecordConfig, record

    leader = make_leader(ports, tmp_path)  # calibrate once, as `lerobot-calibrate` would
    leader.connect(calibrate=False)
    calibrate_by_hand(leader, ports)
    leader.disconnect()
    far = HOME_QPOS.copy()
    far[1] += 1.0  # left shoulder 1 rad away from the follower's start pose
    put(ports, far)

    cfg = RecordConfig(root=tmp_path / "ds", teleop=leader.config, modalities=[], controls="keyboard")
    assert record(cfg, controls=MoveLeaderOnRetry(ports)) == 1
    assert "left arm: Leader and follower differ by more than 0.8 rad: shoulder.pos off by +1.00 rad." in (
        capsys.readouterr().out
    )
    ds = LeRobotDataset(cfg.repo_id, root=cfg.root)
    assert (ds.num_episodes, len(ds)) == (1, 3)
    np.testing.assert_allclose(ds[0]["action"].numpy(), ds[0]["observation.state"].numpy(), atol=0.01)
