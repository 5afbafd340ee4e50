"""The ALOHA-style bimanual robot: two ViperX 300 s arms with parallel grippers, composed with ``mujoco.MjSpec``.

Assets come from the ``robosuite-models`` wheel: ``robots/vx300s/robot.xml`` (one 6-joint arm, torque motors,
no gripper) and ``grippers/aloha_gripper.xml`` (the ALOHA 2 parallel gripper with two slide fingers). The arm is
loaded twice, its names are prefixed ``left/`` and ``right/``, the gripper is attached to each arm's ``hand``
body, and the torque motors are replaced by joint-position actuators. The arms are stiffened so they track joint
targets closely (:class:`ArmStiffness`: gravity compensation, joint friction, damping, position gains >= 400).

Layout (world frame, metres): table top at z = 0 centred on the origin, the left arm's base at x = -0.469
facing +x, the right arm's base at x = +0.469 facing -x, a floor plane at ``FLOOR_Z``. Cameras ``top``,
``left_wrist`` and ``right_wrist`` (plus ``front``). A TCP site sits ``TCP_OFFSET`` ahead of each
``gripper_link`` between the fingertips; its x axis points along the fingers, its y axis along the finger
closing direction.

Action / ``agent_pos`` layout (LeRobot's ALOHA layout, 14-D):
``[L waist, shoulder, elbow, forearm_roll, wrist_angle, wrist_rotate, L gripper, R (same 6), R gripper]``,
joints in radians, gripper normalised 0 (closed) .. 1 (open).
"""

from __future__ import annotations

import importlib.util
import os
from dataclasses import dataclass

import mujoco
import numpy as np

from gym_bimanual.constants import (  # noqa: F401  (the action layout, also read as robot.<name>)
    ACTION_DIM,
    ARM_CHAINS,
    ARM_INDICES,
    ARM_JOINT_NAMES,
    ARMS,
    GRIPPER_INDICES,
)
from gym_bimanual.geometry import quat_from_yaw

# robosuite_models' __init__ imports robosuite (not installed): locate the package without importing it.
ASSETS_DIR = os.path.join(importlib.util.find_spec("robosuite_models").submodule_search_locations[0], "assets")
ARM_XML = os.path.join(ASSETS_DIR, "robots", "vx300s", "robot.xml")
GRIPPER_XML = os.path.join(ASSETS_DIR, "grippers", "aloha_gripper.xml")

ARM_JOINTS = {arm: tuple(f"{arm}/{j}" for j in ARM_JOINT_NAMES) for arm in ARMS}
"""Full joint names per arm, in action order."""
FINGER_JOINTS = {arm: (f"{arm}/left_finger", f"{arm}/right_finger") for arm in ARMS}
"""The two slide joints of each gripper (driven together by the normalised gripper command)."""
BASE_BODIES = {arm: ARM_CHAINS[arm][0] for arm in ARMS}
GRIPPER_LINKS = {arm: f"{arm}/gripper_link" for arm in ARMS}
TCP_SITES = {arm: ARM_CHAINS[arm][1] for arm in ARMS}
TCP_OFFSET = 0.135
"""Distance (m) of the TCP site ahead of ``gripper_link`` along its x axis (between the fingertips)."""

FINGER_BODIES = (
    "left/left_finger_link",
    "left/right_finger_link",
    "right/left_finger_link",
    "right/right_finger_link",
)
"""Finger bodies in tactile pad order: left-arm left, left-arm right, right-arm left, right-arm right finger."""
FINGER_COLLISION_GEOMS = (
    "left/left_finger_collision",
    "left/right_finger_collision",
    "right/left_finger_collision",
    "right/right_finger_collision",
)
"""The fingers' mesh collision geoms, in tactile pad order (the tactile pads are attached to these)."""

ARM_BASE_POS = {"left": (-0.469, 0.0, 0.0), "right": (0.469, 0.0, 0.0)}
ARM_BASE_YAW = {"left": 0.0, "right": np.pi}
TABLE_HALF_SIZE = (0.6, 0.4, 0.02)
FLOOR_Z = -0.75

FINGER_CTRL_RANGE = (0.002, 0.037)
"""Finger slide position (m) for gripper 0 (closed) and 1 (open)."""
HOME_QPOS = np.array([0.0, -0.96, 1.16, 0.0, 0.5, 0.0, 1.0] * 2)
"""A neutral 14-D pose (arms raised, grippers open) used to reset the robot."""


@dataclass(frozen=True)
class ArmStiffness:
    """Joint and actuator settings that make the arms track joint targets closely."""

    shoulder_elbow_kp: float = 1000.0
    """Position gain (N m / rad) of the shoulder and elbow actuators."""
    kp: float = 400.0
    """Position gain (N m / rad) of the waist and the three wrist actuators."""
    damping_ratio: float = 1.0
    """Actuator damping as a ratio of critical damping at the reference pose."""
    joint_damping: float = 2.0
    """Passive joint damping (N m s / rad)."""
    frictionloss: float = 0.5
    """Joint dry friction (N m)."""
    armature: float = 0.05
    """Rotor inertia added to every arm joint (kg m^2)."""


def _absolute_mesh_paths(spec: mujoco.MjSpec, xml_path: str) -> None:
    base = os.path.join(os.path.dirname(xml_path), spec.meshdir or "")
    for mesh in spec.meshes:
        mesh.file = os.path.join(base, mesh.file)
    spec.meshdir = ""


def _rename(spec: mujoco.MjSpec, old: str, new: str) -> None:
    for group in (spec.bodies, spec.joints, spec.sites, spec.geoms, spec.cameras, spec.actuators):
        for element in group:
            if element.name and old in element.name:
                element.name = element.name.replace(old, new)


def _delete_all(spec: mujoco.MjSpec, *kinds: str) -> None:
    """Delete every element of each kind (``spec.<kind>``: ``cameras``, ``actuators``, ...), in that order."""
    for kind in kinds:
        for element in list(getattr(spec, kind)):
            spec.delete(element)


def _arm_spec() -> mujoco.MjSpec:
    """One vx300s arm with the ALOHA gripper on its hand, names without the arm prefix."""
    arm = mujoco.MjSpec.from_file(ARM_XML)
    _absolute_mesh_paths(arm, ARM_XML)
    _delete_all(arm, "cameras", "actuators")
    _rename(arm, "right_arm_mount", "arm_mount")
    _rename(arm, "right_hand", "hand")
    _rename(arm, "right_center", "center")
    _rename(arm, "right/", "")
    gripper = mujoco.MjSpec.from_file(GRIPPER_XML)
    _absolute_mesh_paths(gripper, GRIPPER_XML)
    _delete_all(gripper, "cameras", "sensors", "actuators")
    for side in ("left", "right"):
        gripper.geom(f"{side}_finger_g1").name = f"{side}_finger_collision"
        gripper.geom(f"{side}_finger_g0").name = f"{side}_finger_visual"
    for spec in (arm, gripper):  # drop the assets' marker sites (some are 10 m long visual cylinders)
        _delete_all(spec, "sites")
    mount = arm.body("hand").add_frame()
    mount.attach_body(gripper.body("gripper_base"), "gripper/", "")
    _rename(arm, "gripper/", "")
    gripper_link = arm.body("gripper_link")
    gripper_link.add_site(name="tcp", pos=[TCP_OFFSET, 0, 0], size=[0.005, 0, 0], rgba=[1, 0, 0, 0.5], group=3)
    return arm


def look_at_quat(pos, target) -> np.ndarray:
    """Quaternion of a MuJoCo camera at ``pos`` looking at ``target`` (camera -z forward, +y up-ish)."""
    forward = np.asarray(target, float) - np.asarray(pos, float)
    forward /= np.linalg.norm(forward)
    z = -forward
    up = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.99 else np.array([0.0, 1.0, 0.0])
    x = np.cross(up, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.column_stack([x, y, z]).ravel())
    return quat


def _stiffen(spec: mujoco.MjSpec, arm: str, stiffness: ArmStiffness) -> None:
    for name in ARM_JOINTS[arm]:
        joint = spec.joint(name)
        joint.damping = [stiffness.joint_damping, 0.0, 0.0]
        joint.frictionloss = stiffness.frictionloss
        joint.armature = stiffness.armature
        kp = stiffness.shoulder_elbow_kp if name.endswith(("shoulder", "elbow")) else stiffness.kp
        act = spec.add_actuator(name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_position(kp=kp, dampratio=stiffness.damping_ratio)
        act.ctrlrange = joint.range
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    for name in FINGER_JOINTS[arm]:
        act = spec.add_actuator(name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_position(kp=2000.0, kv=124.0)
        act.ctrlrange = FINGER_CTRL_RANGE
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-20.0, 20.0]
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE


def add_arms(spec: mujoco.MjSpec, stiffness: ArmStiffness = ArmStiffness()) -> None:
    """Attach both arms (with grippers, TCP sites, wrist cameras and position actuators) to ``spec``."""
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC  # the arm asset's contact settings
    spec.option.impratio = 10.0
    for arm in ARMS:
        frame = spec.worldbody.add_frame(pos=ARM_BASE_POS[arm], quat=quat_from_yaw(ARM_BASE_YAW[arm]))
        frame.attach_body(_arm_spec().body("arm_mount"), f"{arm}/", "")
        for body in spec.body(BASE_BODIES[arm]).find_all(mujoco.mjtObj.mjOBJ_BODY):
            body.gravcomp = 1.0
        spec.body(f"{arm}/gripper_base").add_camera(
            name=f"{arm}_wrist",
            pos=[0, -0.0824748, -0.0095955],
            quat=[0.21644, 0.976296, 0.0, 0.0],
            fovy=58.0,
        )
        _stiffen(spec, arm, stiffness)
        spec.add_exclude(bodyname1=BASE_BODIES[arm], bodyname2=f"{arm}/shoulder_link")


def build_scene(stiffness: ArmStiffness = ArmStiffness()) -> mujoco.MjSpec:
    """Table, floor, lights, fixed cameras and both arms; tasks add their objects to the returned spec."""
    spec = mujoco.MjSpec()
    spec.modelname = "gym_bimanual"
    spec.option.timestep = 0.002
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.visual.quality.offsamples = 0
    spec.visual.global_.offwidth = 640
    spec.visual.global_.offheight = 480
    world = spec.worldbody
    world.add_light(
        name="key", pos=[0, -0.5, 2.0], dir=[0, 0.3, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, castshadow=0
    )
    world.add_geom(
        name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3, 3, 0.05], pos=[0, 0, FLOOR_Z], rgba=[0.3, 0.3, 0.35, 1]
    )
    world.add_geom(
        name="table",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=TABLE_HALF_SIZE,
        pos=[0, 0, -TABLE_HALF_SIZE[2]],
        rgba=[0.55, 0.45, 0.35, 1],
        friction=[1.0, 0.005, 0.0001],
    )
    top_pos, front_pos = [0.0, -0.45, 0.85], [0.0, -0.9, 0.45]
    world.add_camera(name="top", pos=top_pos, quat=look_at_quat(top_pos, [0, 0, 0]), fovy=60.0)
    world.add_camera(name="front", pos=front_pos, quat=look_at_quat(front_pos, [0, 0, 0.1]), fovy=55.0)
    add_arms(spec, stiffness)
    return spec


def robot_mjcf() -> str:
    """MJCF of just the two arms: same body frames, joints, world-frame base poses and TCP sites; no meshes,
    no fingers, no actuators, no task objects. Meant for kinematics (e.g. pytorch-kinematics chains rooted at
    ``left/arm_mount`` / ``right/arm_mount`` ending at ``left/tcp`` / ``right/tcp``)."""
    spec = mujoco.MjSpec()
    spec.modelname = "gym_bimanual_arms"
    add_arms(spec)
    for arm in ARMS:
        spec.delete(spec.body(f"{arm}/gripper_base"))
    _delete_all(spec, "geoms", "meshes", "materials", "actuators", "cameras", "excludes")
    spec.compile()
    return spec.to_xml()


def gripper_to_finger(g: np.ndarray | float) -> np.ndarray:
    """Normalised gripper command (0 closed .. 1 open) -> finger slide target (m)."""
    lo, hi = FINGER_CTRL_RANGE
    return lo + np.clip(g, 0.0, 1.0) * (hi - lo)


def finger_to_gripper(q: np.ndarray | float) -> np.ndarray:
    """Finger slide position (m) -> normalised gripper opening, clipped to [0, 1]."""
    lo, hi = FINGER_CTRL_RANGE
    return np.clip((np.asarray(q) - lo) / (hi - lo), 0.0, 1.0)
