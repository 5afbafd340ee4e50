"""Scripted experts for gym-aloha's two tasks: timed end-effector waypoints, as in ACT's scripted policies, followed by
``mink`` differential IK on gym-aloha's own arm model.

ACT (``scripted_policy.py`` of tonyzhaozh/act) scripts each arm as waypoints ``(step, pose, gripper)`` of the mocap
body that gym-aloha's end-effector models weld to each ``gripper_link`` (``bimanual_viperx_end_effector_*.xml``): the
pose moves linearly between waypoints. Here that frame is a site on each ``gripper_link`` of the task's own
joint-position model (placed where the weld holds the mocap body, so ACT's waypoints mean the same), and at every
control step IK turns the two interpolated poses into the 14 joint-position targets ``env.step`` takes, with the
waypoints' gripper commands in gym-aloha's normalised units (0 closed .. 1 open).

A waypoint's pose is a function of the ``Scene`` (object poses read from the physics, privileged, as ACT reads
``env_state``; the poses the arms have reached), evaluated when the arm starts moving toward it. The grasps read the
objects at the episode start; the insertion reads them again once both are held, so the peg is aimed along the
socket where the left gripper actually holds it. The rng draws the meeting point and the tempo of each episode.

    env = tasks.make_env("AlohaInsertion-v0")
    expert = make_expert("AlohaInsertion-v0", env, np.random.default_rng(seed))
    obs, info = env.reset(seed=seed)      # the seed places the objects, as in lerobot-eval
    action = expert(obs)                  # (14,) float32 joint-position targets
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import NamedTuple

import mink
import mujoco
import numpy as np
from gym_aloha.constants import JOINTS, START_ARM_POSE
from gym_bimanual.constants import ARM_JOINT_NAMES, ARMS  # the vx300s joints (vx300s_<arm>/<joint> in the MJCF)

from lerobot_hemidiff.aloha.tasks import (
    CAMERA,
    EPISODE_LENGTH,
    AlohaTask,
    get_task,
    physics_of,
    render_top,
    without_rendering,
)

ARM_DIMS = {arm: [JOINTS.index(f"{arm}_arm_{joint}") for joint in ARM_JOINT_NAMES] for arm in ARMS}
"""Action / ``agent_pos`` dims of each arm's joints (gym_aloha.constants.JOINTS)."""
GRIPPER_DIMS = {arm: JOINTS.index(f"{arm}_arm_gripper") for arm in ARMS}
"""Action / ``agent_pos`` dim of each gripper."""
EE_SITES = {arm: f"{arm}_ee" for arm in ARMS}
"""The IK model's site per arm: the frame ACT's waypoints place (gym-aloha's mocap frame)."""
BOX, PEG, SOCKET = "red_box_joint", "red_peg_joint", "blue_socket_joint"
"""Free joints of the cube (transfer cube), the peg and the socket (insertion) in gym-aloha's MJCF."""
MEET_JITTER = np.array([0.02, 0.03, 0.02])
"""Half-range (m) of the uniform offset the rng adds to a task's meeting point."""
TEMPO = (0.92, 1.04)
"""Range of the factor the rng scales every waypoint's step by."""
INSERTION_STANDOFF = 0.16
"""Peg centre ahead of the socket centre along its axis (m) before the push: the peg is clear of the socket."""
INSERTION_ENTRY = 0.125
"""Peg centre ahead of the socket centre (m) just before it enters (the socket's mouth is at 0.06 + 0.06)."""
INSERTION_DEPTH = 0.09
"""Peg centre ahead of the socket centre at the end of the push (m); the peg meets the pin at 0.10 (pin half-length
0.04 plus peg half-length 0.06), so the push ends pressing the pin."""


def ee_offsets(task: AlohaTask) -> dict[str, mink.SE3]:
    """Pose, in each ``gripper_link`` frame, of the mocap body welded to it in gym-aloha's end-effector model (the
    inverse of the weld's ``relpose``, which MuJoCo computes from the model's reference pose)."""
    model = mujoco.MjModel.from_xml_path(str(task.end_effector_mjcf))
    offsets = {}
    for i in np.flatnonzero(model.eq_type == mujoco.mjtEq.mjEQ_WELD):
        gripper = model.body(model.eq_obj2id[i]).name  # vx300s_<arm>/gripper_link
        relpose = model.eq_data[i, 3:10]  # gripper_link in the mocap frame: position (3), quaternion wxyz (4)
        arm = gripper.split("/")[0].removeprefix("vx300s_")
        offsets[arm] = mink.SE3(np.concatenate([relpose[3:], relpose[:3]])).inverse()
    if sorted(offsets) != sorted(ARMS):
        raise ValueError(f"{task.end_effector_mjcf}: expected a weld per arm {ARMS}, found {sorted(offsets)}")
    return offsets


def ik_model(task: AlohaTask) -> mujoco.MjModel:
    """gym-aloha's joint-position model of the task without its free objects, with an ``EE_SITES`` site per arm."""
    spec = mujoco.MjSpec.from_file(str(task.mjcf))
    for body in [b for b in spec.bodies if any(j.type == mujoco.mjtJoint.mjJNT_FREE for j in b.joints)]:
        spec.delete(body)
    for arm, offset in ee_offsets(task).items():
        spec.body(f"vx300s_{arm}/gripper_link").add_site(
            name=EE_SITES[arm], pos=offset.translation(), quat=offset.rotation().wxyz)
    return spec.compile()


class BimanualIK:
    """Differential IK of both ``EE_SITES`` on the arms-only model, in the 14-D ``agent_pos`` layout.

    A light posture task pulls toward gym-aloha's start pose, ``roll_cost`` times harder on the forearm roll: with the
    wrist near straight, forearm roll and wrist rotate turn about nearly one axis, and the IK would otherwise drift
    along that pair into their joint limits."""

    def __init__(self, task: AlohaTask, posture_cost: float = 1e-3, roll_cost: float = 5e-2, iterations: int = 10):
        self.model = ik_model(task)
        self.iterations = iterations
        self.configuration = mink.Configuration(self.model)
        self.frames = {arm: mink.FrameTask(site, "site", position_cost=1.0, orientation_cost=1.0, lm_damping=1e-2)
                       for arm, site in EE_SITES.items()}
        cost = np.full(self.model.nv, posture_cost)
        for arm in ARMS:
            cost[self.model.joint(f"vx300s_{arm}/forearm_roll").dofadr[0]] = roll_cost
        self.posture = mink.PostureTask(self.model, cost=cost)
        self.posture.set_target(np.asarray(START_ARM_POSE, float))
        self.limits = [mink.ConfigurationLimit(self.model)]
        self._qadr = {arm: [self.model.joint(f"vx300s_{arm}/{j}").qposadr[0] for j in ARM_JOINT_NAMES] for arm in ARMS}

    def _model_q(self, q14: np.ndarray) -> np.ndarray:
        # The arms-only model's qpos has the layout of START_ARM_POSE (gym-aloha's physics qpos[:16]); the fingers
        # keep their start values, which are in range and do not move the sites.
        q = np.asarray(START_ARM_POSE, float)
        for arm in ARMS:
            q[self._qadr[arm]] = q14[ARM_DIMS[arm]]
        return q

    def ee_poses(self, q14: np.ndarray) -> dict[str, mink.SE3]:
        """World pose of each arm's site at joint positions ``q14``."""
        self.configuration.update(self._model_q(q14))
        return {arm: self.configuration.get_transform_frame_to_world(site, "site") for arm, site in EE_SITES.items()}

    def solve(self, q14: np.ndarray, goals: dict[str, mink.SE3]) -> np.ndarray:
        """Joint positions near ``q14`` that bring the sites to ``goals`` (grippers copied from ``q14``)."""
        self.configuration.update(self._model_q(q14))
        for arm, goal in goals.items():
            self.frames[arm].set_target(goal)
        tasks, dt = [*self.frames.values(), self.posture], 0.1
        for _ in range(self.iterations):
            velocity = mink.solve_ik(self.configuration, tasks, dt, "daqp", damping=1e-3, limits=self.limits)
            self.configuration.integrate_inplace(velocity, dt)
            if np.linalg.norm(velocity) * dt < 1e-6:
                break
        out = np.array(q14, dtype=float)
        for arm in ARMS:
            out[ARM_DIMS[arm]] = self.configuration.q[self._qadr[arm]]
        return out


class Scene:
    """What a waypoint's pose reads: object poses from the physics, and each arm's site pose commanded at the last
    step."""

    def __init__(self, physics):
        self.physics = physics
        self.commanded: dict[str, mink.SE3] = {}

    def object_pose(self, joint: str) -> mink.SE3:
        """World pose of the object on free joint ``joint`` (its qpos: position, quaternion wxyz)."""
        qpos = np.array(self.physics.named.data.qpos[joint])
        return mink.SE3(np.concatenate([qpos[3:], qpos[:3]]))


PoseFn = Callable[[Scene], mink.SE3]


@dataclass(frozen=True)
class Waypoint:
    """An arm's site reaches ``pose`` with gripper command ``gripper`` at control step ``step`` (before tempo)."""

    step: int
    gripper: float
    pose: PoseFn | None = None
    """Evaluated when the arm starts toward the waypoint; None holds the previous pose."""


def fixed(xyz, rotation: mink.SO3) -> PoseFn:
    """A pose known in advance."""
    target = mink.SE3.from_rotation_and_translation(rotation, np.asarray(xyz, float))
    return lambda scene: target


Plan = Callable[[Scene, np.random.Generator], dict[str, list[Waypoint]]]
"""Builds an episode's waypoints per arm at its first step."""


class Target(NamedTuple):
    """Where a segment of an arm's motion starts or ends: the step (after tempo), the site pose, the gripper."""

    step: int
    pose: mink.SE3
    gripper: float


def meeting_point(centre, rng: np.random.Generator) -> np.ndarray:
    """``centre`` moved by the episode's draw within ``MEET_JITTER``."""
    return np.asarray(centre, float) + rng.uniform(-1.0, 1.0, 3) * MEET_JITTER


def transfer_cube_plan(scene: Scene, rng: np.random.Generator) -> dict[str, list[Waypoint]]:
    """ACT's PickAndTransferPolicy: the right arm picks the cube top-down at 60 degrees and carries it to the meeting
    point, the left arm (fingers closing vertically) grasps it there, the right releases and backs off."""
    box = scene.object_pose(BOX).translation()
    meet = meeting_point([0.0, 0.5, 0.25], rng)
    pick = mink.SO3.from_y_radians(-np.pi / 3)
    left_meet, left_back = mink.SO3.from_x_radians(np.pi / 2), mink.SO3.identity()
    return {
        "left": [
            Waypoint(100, 1.0, fixed(meet + [-0.1, 0.0, -0.02], left_meet)),  # approach the meeting point
            Waypoint(260, 1.0, fixed(meet + [0.02, 0.0, -0.02], left_meet)),  # around the cube
            Waypoint(310, 0.0),  # close
            Waypoint(360, 0.0, fixed(meet + [-0.1, 0.0, -0.02], left_back)),  # pull the cube away
            Waypoint(400, 0.0),
        ],
        "right": [
            Waypoint(90, 1.0, fixed(box + [0.0, 0.0, 0.08], pick)),  # above the cube
            Waypoint(130, 1.0, fixed(box + [0.0, 0.0, -0.015], pick)),  # down around it
            Waypoint(170, 0.0),  # close
            Waypoint(200, 0.0, fixed(meet + [0.05, 0.0, 0.0], pick)),  # lift toward the meeting point
            Waypoint(220, 0.0, fixed(meet, pick)),
            Waypoint(310, 1.0),  # open once the left holds it
            Waypoint(360, 1.0, fixed(meet + [0.1, 0.0, 0.0], pick)),  # back off
            Waypoint(400, 1.0),
        ],
    }


def aim_peg(standoff: float, socket_held_at: PoseFn | None = None) -> PoseFn:
    """Right-site pose putting the peg ``standoff`` metres ahead of the socket centre along the socket's axis and
    parallel to it, with the grasps as they are now (object poses relative to the commanded site poses). With
    ``socket_held_at``, the socket is taken where it will be once the left site gets there."""

    def pose(scene: Scene) -> mink.SE3:
        socket = scene.object_pose(SOCKET)
        if socket_held_at is not None:
            socket = socket_held_at(scene) @ scene.commanded["left"].inverse() @ socket
        peg_in_hand = scene.commanded["right"].inverse() @ scene.object_pose(PEG)
        return socket @ mink.SE3.from_translation(np.array([standoff, 0.0, 0.0])) @ peg_in_hand.inverse()

    return pose


def insertion_plan(scene: Scene, rng: np.random.Generator) -> dict[str, list[Waypoint]]:
    """ACT's InsertionPolicy for the grasps and the lift (left: socket, right: peg, both top-down at 60 degrees),
    then a closed-loop insertion: with both held still, the peg is aimed along the socket's axis and pushed in."""
    peg = scene.object_pose(PEG).translation()
    socket = scene.object_pose(SOCKET).translation()
    meet = meeting_point([0.0, 0.5, 0.15], rng)
    left_grip, right_grip = mink.SO3.from_y_radians(np.pi / 3), mink.SO3.from_y_radians(-np.pi / 3)
    socket_held_at = fixed(meet + [-0.05, 0.0, 0.0], left_grip)
    return {
        "left": [
            Waypoint(120, 1.0, fixed(socket + [0.0, 0.0, 0.08], left_grip)),  # above the socket
            Waypoint(170, 1.0, fixed(socket + [0.0, 0.0, -0.03], left_grip)),  # down around it
            Waypoint(220, 0.0),  # close
            Waypoint(270, 0.0, fixed(meet + [-0.1, 0.0, 0.0], left_grip)),  # lift toward the meeting point
            Waypoint(295, 0.0, socket_held_at),  # hold the socket there
            Waypoint(400, 0.0),
        ],
        "right": [
            Waypoint(120, 1.0, fixed(peg + [0.0, 0.0, 0.08], right_grip)),
            Waypoint(170, 1.0, fixed(peg + [0.0, 0.0, -0.03], right_grip)),
            Waypoint(220, 0.0),
            Waypoint(270, 0.0, fixed(meet + [0.1, 0.0, 0.0], right_grip)),
            Waypoint(280, 0.0),  # settle
            Waypoint(300, 0.0, aim_peg(INSERTION_STANDOFF, socket_held_at)),  # line the peg up with the socket
            Waypoint(308, 0.0),
            Waypoint(318, 0.0, aim_peg(INSERTION_STANDOFF)),  # correct what the first aim missed
            Waypoint(324, 0.0),
            Waypoint(340, 0.0, aim_peg(INSERTION_ENTRY)),  # up to the socket's mouth
            Waypoint(346, 0.0),
            Waypoint(354, 0.0, aim_peg(INSERTION_ENTRY)),
            Waypoint(358, 0.0),
            Waypoint(378, 0.0, aim_peg(INSERTION_DEPTH)),  # push it in along the socket's axis
            Waypoint(400, 0.0),
        ],
    }


PLANS: dict[str, Plan] = {"AlohaTransferCube-v0": transfer_cube_plan, "AlohaInsertion-v0": insertion_plan}
"""Each task's waypoint plan, by gym id."""


class WaypointExpert:
    """Follows a task's waypoint plan: ``reset()`` before an episode, then ``expert(obs) -> action`` each step."""

    def __init__(self, task: AlohaTask, physics, rng: np.random.Generator, plan: Plan):
        self.rng = rng
        self.plan = plan
        self.scene = Scene(physics)
        self.ik = BimanualIK(task)
        self.reset()

    def reset(self) -> None:
        self.step = 0
        self._q: np.ndarray | None = None
        self._tempo = 1.0
        self._waypoints: dict[str, list[Waypoint]] = {}
        self._segments: dict[str, tuple[Target, Target]] = {}

    def _begin(self, q14: np.ndarray) -> None:
        self._q = q14.copy()
        self._tempo = self.rng.uniform(*TEMPO)
        self.scene.commanded = self.ik.ee_poses(q14)
        self._waypoints = {arm: list(wps) for arm, wps in self.plan(self.scene, self.rng).items()}
        for arm in ARMS:
            start = Target(-1, self.scene.commanded[arm], float(q14[GRIPPER_DIMS[arm]]))
            self._segments[arm] = (start, start)

    def _advance(self, arm: str) -> None:
        """After the step that commanded a segment's end, start the segment toward the arm's next waypoint."""
        _, end = self._segments[arm]
        while self._waypoints[arm] and self.step > end.step:
            waypoint = self._waypoints[arm].pop(0)
            pose = waypoint.pose(self.scene) if waypoint.pose is not None else end.pose
            end = Target(round(waypoint.step * self._tempo), pose, waypoint.gripper)
            self._segments[arm] = (self._segments[arm][1], end)

    def __call__(self, obs: dict) -> np.ndarray:
        if self._q is None:
            self._begin(np.asarray(obs["agent_pos"], dtype=float))
        goals, grippers = {}, {}
        for arm in ARMS:
            self._advance(arm)
            start, end = self._segments[arm]
            alpha = float(np.clip((self.step - start.step) / max(end.step - start.step, 1), 0.0, 1.0))
            goals[arm] = start.pose.interpolate(end.pose, alpha)
            grippers[arm] = start.gripper + alpha * (end.gripper - start.gripper)
        self.scene.commanded = goals
        self._q = self.ik.solve(self._q, goals)
        action = self._q.copy()
        for arm in ARMS:
            action[GRIPPER_DIMS[arm]] = grippers[arm]
        self.step += 1
        return action.astype(np.float32)


def make_expert(task: str, env, rng: np.random.Generator | None = None) -> WaypointExpert:
    """The scripted expert of ALOHA task ``task`` (gym id) acting in ``env`` (``tasks.make_env(task)``)."""
    spec = get_task(task)
    rng = np.random.default_rng() if rng is None else rng
    return WaypointExpert(spec, physics_of(env), rng, PLANS[spec.gym_id])


@dataclass
class Step:
    """One control step of an episode: the observation, the action taken from it, and what the env returned."""

    obs: dict
    action: np.ndarray
    reward: float
    success: bool


def episode(env, expert: WaypointExpert, seed: int, max_steps: int = EPISODE_LENGTH, after_success: int = 0,
            image_size: tuple[int, int] | None = None) -> Iterator[Step]:
    """Run ``expert`` from ``env.reset(seed=seed)`` without gym-aloha's renders, yielding every step until
    ``after_success`` steps after the first success (reward 4, ``info["is_success"]``) or ``max_steps`` steps. With
    ``image_size`` (height, width), each observation's ``pixels/top`` is the top camera drawn at that size
    (``tasks.render_top``); without, it is empty."""

    def observe(obs: dict) -> dict:
        if image_size is not None:
            obs["pixels"] = {CAMERA: render_top(env, *image_size)}
        return obs

    with without_rendering(env):
        expert.reset()
        obs = observe(env.reset(seed=seed)[0])
        remaining = None  # steps still to run after the first success
        for _ in range(max_steps):
            action = expert(obs)
            next_obs, reward, _, _, info = env.step(action)
            yield Step(obs, action, float(reward), bool(info["is_success"]))
            if remaining is None and info["is_success"]:
                remaining = after_success
            elif remaining is not None:
                remaining -= 1
            if remaining == 0:
                return
            obs = observe(next_obs)


@dataclass
class Outcome:
    """How one scripted episode went."""

    success: bool
    """Reward 4 at some step, as lerobot-eval counts it."""
    steps: int
    """Steps taken (up to the first success)."""
    max_reward: float
    """Highest reward (gym-aloha's stages: 1 touch .. 4 done)."""


def rollout(env, expert: WaypointExpert, seed: int, max_steps: int = EPISODE_LENGTH) -> Outcome:
    """One episode to its first success or ``max_steps``, without rendering."""
    steps, best, success = 0, 0.0, False
    for step in episode(env, expert, seed, max_steps):
        steps, best, success = steps + 1, max(best, step.reward), step.success
    return Outcome(success, steps, best)
