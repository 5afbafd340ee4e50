"""The robot layout and the default sensor settings of gym_bimanual, defined once (plain Python, no MuJoCo).

Everything else (the environment, the sensor suite, the LeRobot env config, the demo and teleoperation CLIs, the
dataset writer, the GELLO teleoperator) imports these; ``docs/interfaces.md`` describes them.
"""

from __future__ import annotations

# ------------------------------------------------------------------------------------------------- robot layout
ARMS = ("left", "right")
ARM_JOINT_NAMES = ("waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate")
"""The six ViperX 300 s arm joints, base to wrist."""
ARM_INDICES = {"left": slice(0, 6), "right": slice(7, 13)}
"""Action / ``agent_pos`` dims of each arm's six joints."""
GRIPPER_INDICES = (6, 13)
"""Action / ``agent_pos`` dim of the left and right gripper (0 closed .. 1 open)."""
ACTION_DIM = 14
"""ALOHA layout ``[L 6 joints, L gripper, R 6 joints, R gripper]``: the action and ``agent_pos`` size."""
ARM_JOINT_DIMS = {arm: tuple(range(ACTION_DIM))[ARM_INDICES[arm]] for arm in ARMS}
"""``ARM_INDICES`` as tuples of dims, base to wrist: left 0-5, right 7-12."""
ARM_DIMS = {arm: (*ARM_JOINT_DIMS[arm], gripper) for arm, gripper in zip(ARMS, GRIPPER_INDICES, strict=True)}
"""Action / ``agent_pos`` dims of each arm, its joints then its gripper: left 0-6, right 7-13."""
STATE_NAMES = tuple(f"{arm}_{joint}" for arm in ARMS for joint in (*ARM_JOINT_NAMES, "gripper"))
"""Names of the 14 action / state dims, in order (LeRobot feature ``names``)."""
ARM_CHAINS = {arm: (f"{arm}/arm_mount", f"{arm}/tcp") for arm in ARMS}
"""Each arm's kinematic chain in the robot's MJCF: (base body, TCP site)."""

# ------------------------------------------------------------------------------------------------- sensors
CAMERAS = ("top", "left_wrist", "right_wrist")
"""Cameras observed by default (images, and the views fused into the point cloud)."""
IMAGE_SIZE = (96, 128)
"""Default observation image (height, width) in pixels."""
RENDER_CAMERA = "top"
"""Camera ``env.render()`` draws (evaluation videos)."""
RENDER_SIZE = (480, 640)
"""Default ``env.render()`` image (height, width): the scene's offscreen buffer size."""
NUM_POINTS = 512
"""Default points per point cloud / semantic cloud after farthest-point sampling."""
WORKSPACE_BOX = ((-0.45, -0.35, -0.01), (0.45, 0.35, 0.6))
"""Default world-frame point-cloud crop box (min xyz, max xyz) in metres; it keeps the table top."""
CONTROL_HZ = 10.0
"""Default control rate (Hz)."""
