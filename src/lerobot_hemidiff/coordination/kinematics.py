"""Differentiable, batched forward kinematics of the two arms' tool centre points (TCPs).

The robot description (MJCF or URDF text) is the same one the simulation uses. Each arm is one
pytorch-kinematics ``SerialChain`` from its base (``root``) to its TCP; the chain rooted at the base
does not include the base's own pose, so the base's world pose is computed once from the description
and composed in front. The description text and its SHA-256 fingerprint are buffers of
:class:`BimanualKinematics`, so a checkpoint carries its kinematics, and loading a checkpoint into a
module built from a different description raises :class:`RobotDescriptionMismatchError`.

Packaged robots (:data:`ROBOTS`) ship their kinematics-only description and their arms' chains, so
``load_robot_description("gym_aloha")`` and :func:`robot_chains` need neither the simulator nor its meshes.
"""

from __future__ import annotations

import hashlib
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
import pytorch_kinematics as pk
import pytorch_kinematics.mjcf as pk_mjcf
import torch
from gym_bimanual.constants import ARM_CHAINS, ARM_JOINT_DIMS, ARMS
from torch import nn

# pytorch-kinematics 0.10 keys its MuJoCo joint-type map by ``mjtJoint`` enums; with mujoco >= 4 a
# numpy integer no longer looks up an enum key (``KeyError: np.int32(3)`` for every hinge). Integer
# keys match both, so re-key the map once (idempotent).
pk_mjcf.JOINT_TYPE_MAP = {int(k): v for k, v in pk_mjcf.JOINT_TYPE_MAP.items()}

_MJCF_ELEMENTS_NOT_KINEMATIC = (
    "geoms", "meshes", "textures", "materials", "hfields", "skins", "flexes", "actuators", "sensors",
    "tendons", "equalities", "pairs", "excludes", "keys", "cameras", "lights",
)


class RobotDescriptionMismatchError(ValueError):
    """A checkpoint's robot description differs from the one the policy was configured with."""


@dataclass(frozen=True)
class ArmChain:
    """Where one arm's serial chain lies in the robot description and in the action vector."""

    root: str
    """Base body (MJCF) or link (URDF) of the arm; it must not move (no joint on it or above it)."""
    tcp: str
    """Tool centre point: a site or body (MJCF) or a link (URDF) the chain ends at."""
    joint_dims: tuple[int, ...]
    """Indices of this arm's joints in the action vector, in chain order (base to TCP)."""


@dataclass(frozen=True)
class PackagedRobot:
    """A robot whose kinematics-only description ships with this package."""

    description: Path
    """Its kinematics-only MJCF (:func:`kinematic_mjcf` of the simulator's XML), committed as a file."""
    chains: dict[str, tuple[str, str]]
    """Each arm's ``(base body, TCP site)`` in ``description``, keyed ``"left"`` / ``"right"``."""


_ASSETS = Path(__file__).parent / "assets"
ROBOTS = {
    # kinematic_mjcf(gym_bimanual.robot.robot_mjcf())
    "gym_bimanual": PackagedRobot(_ASSETS / "bimanual_robot.xml", ARM_CHAINS),
    # kinematic_mjcf(gym_aloha.constants.ASSETS_DIR / "bimanual_viperx_transfer_cube.xml"): its vx300s arms (the
    # insertion task's are the same); each TCP is the calibration site 0.15 m ahead of the gripper link, between
    # the fingertips.
    "gym_aloha": PackagedRobot(
        _ASSETS / "gym_aloha_robot.xml", {arm: (f"vx300s_{arm}", f"cali_{arm}_site1") for arm in ARMS}
    ),
}
"""Packaged robots by the name ``robot_description`` accepts."""
DEFAULT_ROBOT = "gym_bimanual"
"""The robot ``robot_description=None`` means."""
DEFAULT_ROBOT_DESCRIPTION = ROBOTS[DEFAULT_ROBOT].description
"""The packaged default robot's description file."""


def _known_robots() -> str:
    return ", ".join(repr(name) for name in ROBOTS)


def robot_chains(robot: str | None) -> dict[str, tuple[str, str]]:
    """Each arm's ``(base body, TCP site)`` chain of the packaged robot named ``robot`` (``None``: the default)."""
    name = DEFAULT_ROBOT if robot is None else robot
    if name not in ROBOTS:
        raise ValueError(
            f"robot description {robot!r} is not a packaged robot (known robots: {_known_robots()}), so it has no "
            "default arm chains: give them with --policy.left_arm_chain and --policy.right_arm_chain"
        )
    return dict(ROBOTS[name].chains)


def description_fingerprint(description: str) -> str:
    """SHA-256 hex digest of a robot description's text."""
    return hashlib.sha256(description.encode("utf-8")).hexdigest()


def kinematic_mjcf(source: str | Path) -> str:
    """A self-contained, kinematics-only MJCF (bodies, joints, sites) from an MJCF file (a ``Path``) or XML text
    (a ``str``).

    Geometry, meshes, actuators, sensors and the like are removed, so the text compiles without any
    mesh file and is stable to fingerprint. Bodies keep their inertials; bodies left without mass are
    given a tiny one (``boundmass``) so the model still compiles.
    """
    spec = mujoco.MjSpec.from_file(str(source)) if isinstance(source, Path) else mujoco.MjSpec.from_string(source)
    for collection in _MJCF_ELEMENTS_NOT_KINEMATIC:
        for element in list(getattr(spec, collection)):
            spec.delete(element)
    spec.compiler.boundmass = max(spec.compiler.boundmass, 1e-6)
    spec.compiler.boundinertia = max(spec.compiler.boundinertia, 1e-9)
    spec.compile()
    return spec.to_xml()


def load_robot_description(source: str | Path | None) -> str:
    """The robot description text from ``source``.

    ``None`` gives the packaged default; the name of a packaged robot (a key of :data:`ROBOTS`) gives its
    packaged text (a name wins over a file of that name); a path ending in ``.urdf`` is read as URDF text;
    any other path is read as MJCF and reduced to :func:`kinematic_mjcf` (so meshes next to it are not needed).
    """
    if source is None:
        source = DEFAULT_ROBOT
    if isinstance(source, str) and source in ROBOTS:
        return ROBOTS[source].description.read_text()
    path = Path(source).expanduser()
    if not path.is_file():
        raise FileNotFoundError(
            f"robot description {str(source)!r} is not a file (expected an MJCF .xml or a .urdf) nor a packaged "
            f"robot (known robots: {_known_robots()})"
        )
    if path.suffix.lower() == ".urdf":
        return path.read_text()
    return kinematic_mjcf(path)


def _description_format(description: str) -> str:
    try:
        tag = ET.fromstring(description).tag
    except ET.ParseError as err:
        raise ValueError(f"robot description is not valid XML: {err}") from err
    if tag == "mujoco":
        return "mjcf"
    if tag == "robot":
        return "urdf"
    raise ValueError(f"robot description has root element <{tag}>; expected <mujoco> (MJCF) or <robot> (URDF)")


def _homogeneous(rotation: np.ndarray, translation: np.ndarray) -> torch.Tensor:
    transform = np.eye(4)
    transform[:3, :3] = rotation
    transform[:3, 3] = translation
    return torch.as_tensor(transform, dtype=torch.float32)


def _mjcf_arm(description: str, model: mujoco.MjModel, arm: ArmChain) -> tuple[pk.SerialChain, torch.Tensor]:
    body_names = [model.body(i).name for i in range(model.nbody)]
    site_names = [model.site(i).name for i in range(model.nsite)]
    if arm.root not in body_names:
        raise ValueError(f"arm root {arm.root!r} is not a body of the robot description; bodies: {body_names}")
    if arm.tcp not in body_names and arm.tcp not in site_names:
        raise ValueError(
            f"arm TCP {arm.tcp!r} is neither a body nor a site of the robot description; "
            f"bodies: {body_names}; sites: {site_names}"
        )
    body = model.body(arm.root).id
    while body != 0:
        if model.body_jntnum[body] > 0:
            raise ValueError(
                f"arm root {arm.root!r} moves (body {model.body(body).name!r} has a joint): root the arm at a fixed base body"
            )
        body = model.body_parentid[body]
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    root = model.body(arm.root).id
    base = _homogeneous(data.xmat[root].reshape(3, 3), data.xpos[root])
    chain = pk.SerialChain(pk.build_chain_from_mjcf(description, body=arm.root), arm.tcp)
    for name in chain.get_joint_parameter_names():
        if np.any(model.joint(name).pos != 0):
            raise ValueError(
                f"joint {name!r} has a non-zero pos {model.joint(name).pos.tolist()}, which pytorch-kinematics "
                "ignores for MJCF: move the joint's offset into its body's pos"
            )
    return chain, base


def _urdf_arm(full_chain: pk.Chain, arm: ArmChain) -> tuple[pk.SerialChain, torch.Tensor]:
    links = full_chain.get_link_names()
    for role, name in (("root", arm.root), ("TCP", arm.tcp)):
        if name not in links:
            raise ValueError(f"arm {role} {name!r} is not a link of the robot description; links: {links}")
    to_root = pk.SerialChain(full_chain, arm.root)
    if to_root.n_joints:
        raise ValueError(
            f"arm root {arm.root!r} moves (joints {to_root.get_joint_parameter_names()} lie above it): "
            "root the arm at a fixed base link"
        )
    base = to_root.forward_kinematics(torch.zeros(1, 0)).get_matrix()[0]
    return pk.SerialChain(full_chain, arm.tcp, arm.root), base


def _same_kinematics(first: pk.SerialChain, second: pk.SerialChain, samples: int = 16) -> bool:
    """Whether two chains (each from its own base) give the same TCP pose for the same joint values, as the
    two arms of a mirrored bimanual robot do (checked on random joint vectors)."""
    if first.n_joints != second.n_joints:
        return False
    q = torch.rand(samples, first.n_joints, generator=torch.Generator().manual_seed(0)) * 6.0 - 3.0
    with torch.no_grad():
        return torch.allclose(first.forward_kinematics(q).get_matrix(), second.forward_kinematics(q).get_matrix(),
                              atol=1e-6)


def _packaged_robot_named(fingerprint: str) -> str | None:
    """The name of the packaged robot whose description has this fingerprint, if any."""
    for name, robot in ROBOTS.items():
        if description_fingerprint(robot.description.read_text()) == fingerprint:
            return name
    return None


def _packaged_note(robot: str | None) -> str:
    return f", the packaged robot {robot!r}" if robot else ""


class BimanualKinematics(nn.Module):
    """World-frame TCP poses of both arms from (unnormalised) joint actions, differentiable and batched.

    Args:
        description: MJCF or URDF text (see :func:`load_robot_description`).
        left: the left arm's chain; right: the right arm's chain.
    """

    def __init__(self, description: str, left: ArmChain, right: ArmChain):
        super().__init__()
        self.left, self.right = left, right
        self.action_dim_min = max(max(left.joint_dims), max(right.joint_dims)) + 1
        kind = _description_format(description)
        if kind == "mjcf":
            model = mujoco.MjModel.from_xml_string(description)
            arms = [_mjcf_arm(description, model, arm) for arm in (left, right)]
        else:
            full_chain = pk.build_chain_from_urdf(description)
            arms = [_urdf_arm(full_chain, arm) for arm in (left, right)]
        (self._left_chain, left_base), (self._right_chain, right_base) = arms
        for side, arm, chain in (("left", left, self._left_chain), ("right", right, self._right_chain)):
            joints = chain.get_joint_parameter_names()
            if len(arm.joint_dims) != len(joints):
                raise ValueError(
                    f"{side} arm: joint_dims {list(arm.joint_dims)} has {len(arm.joint_dims)} entries but the chain "
                    f"{arm.root!r} -> {arm.tcp!r} has {len(joints)} joints {joints}"
                )
        self._shared_chain = _same_kinematics(self._left_chain, self._right_chain)
        self.register_buffer("left_base", left_base, persistent=False)
        self.register_buffer("right_base", right_base, persistent=False)
        self.description_fingerprint = description_fingerprint(description)
        self.register_buffer("robot_description", torch.frombuffer(bytearray(description.encode("utf-8")), dtype=torch.uint8))
        self.register_buffer(
            "robot_description_sha256",
            torch.frombuffer(bytearray.fromhex(self.description_fingerprint), dtype=torch.uint8),
        )

    @property
    def description(self) -> str:
        """The robot description text this module was built from."""
        return bytes(self.robot_description.cpu().tolist()).decode("utf-8")

    def _chain_on(self, chain: pk.SerialChain, device: torch.device) -> pk.SerialChain:
        if chain.device != device:
            with torch.inference_mode(False):  # the chain's tensors must stay usable by autograd
                chain.to(device=device)
        return chain

    def forward(self, joints: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """TCP poses ``(T_left, T_right)``, each ``(..., 4, 4)`` float32, from joint actions ``(..., D)``."""
        if joints.shape[-1] < self.action_dim_min:
            raise ValueError(
                f"joint actions have {joints.shape[-1]} dims; the arms' joint_dims need at least {self.action_dim_min}"
            )
        flat = joints.reshape(-1, joints.shape[-1]).to(torch.float32)
        left_q, right_q = flat[:, list(self.left.joint_dims)], flat[:, list(self.right.joint_dims)]
        if self._shared_chain:  # mirrored arms: one batched FK call for both
            chain = self._chain_on(self._left_chain, flat.device)
            left_tcp, right_tcp = chain.forward_kinematics(torch.cat([left_q, right_q])).get_matrix().split(len(flat))
        else:
            left_tcp = self._chain_on(self._left_chain, flat.device).forward_kinematics(left_q).get_matrix()
            right_tcp = self._chain_on(self._right_chain, flat.device).forward_kinematics(right_q).get_matrix()
        shape = (*joints.shape[:-1], 4, 4)
        return (self.left_base @ left_tcp).reshape(shape), (self.right_base @ right_tcp).reshape(shape)

    def relative_pose(self, joints: torch.Tensor) -> torch.Tensor:
        """The right TCP in the left TCP's frame, ``T_L^-1 T_R`` ``(..., 4, 4)``, from joint actions ``(..., D)``."""
        left, right = self(joints)
        rotation_l_t = left[..., :3, :3].transpose(-1, -2)
        relative = torch.zeros_like(right)
        relative[..., :3, :3] = rotation_l_t @ right[..., :3, :3]
        relative[..., :3, 3] = (rotation_l_t @ (right[..., :3, 3] - left[..., :3, 3]).unsqueeze(-1)).squeeze(-1)
        relative[..., 3, 3] = 1.0
        return relative

    def check_description(self, state_dict: dict[str, torch.Tensor], prefix: str = "") -> None:
        """Raise :class:`RobotDescriptionMismatchError` if ``state_dict`` was saved with another robot description."""
        key = prefix + "robot_description_sha256"
        if key in state_dict:
            saved = bytes(state_dict[key].cpu().tolist()).hex()
            if saved != self.description_fingerprint:
                text_key = prefix + "robot_description"
                saved_len = state_dict[text_key].numel() if text_key in state_dict else "unknown"
                saved_robot = _packaged_robot_named(saved)
                fix = f": --policy.robot_description={saved_robot}" if saved_robot else ""
                raise RobotDescriptionMismatchError(
                    f"the checkpoint was trained with robot description sha256 {saved} ({saved_len} bytes"
                    f"{_packaged_note(saved_robot)}) but the policy is configured with sha256 "
                    f"{self.description_fingerprint} ({self.robot_description.numel()} bytes"
                    f"{_packaged_note(_packaged_robot_named(self.description_fingerprint))}): point "
                    "`robot_description` at the robot the checkpoint was trained on (its text is stored in the "
                    f"checkpoint){fix}"
                )

    def _load_from_state_dict(self, state_dict, prefix, local_metadata, strict, missing_keys, unexpected_keys, error_msgs):
        self.check_description(state_dict, prefix)
        super()._load_from_state_dict(state_dict, prefix, local_metadata, strict, missing_keys, unexpected_keys, error_msgs)


DEFAULT_LEFT_ARM = ArmChain(*ROBOTS[DEFAULT_ROBOT].chains["left"], joint_dims=ARM_JOINT_DIMS["left"])
"""The default robot's left arm: its six joints' action dims (its gripper stays outside FK)."""
DEFAULT_RIGHT_ARM = ArmChain(*ROBOTS[DEFAULT_ROBOT].chains["right"], joint_dims=ARM_JOINT_DIMS["right"])
"""The default robot's right arm: its six joints' action dims (its gripper stays outside FK)."""
