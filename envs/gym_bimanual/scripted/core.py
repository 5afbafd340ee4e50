"""Phase-based scripted bimanual expert: differential IK with ``mink`` on the two TCP sites.

An expert is a list of :class:`Phase` objects. When a phase starts, its ``targets`` callable reads the env's
``privileged_state()`` and returns world-frame 4x4 TCP goals for the arms (``None`` = keep the current goal).
At each control step the commanded TCP poses move toward the goals at the phase's Cartesian speed (straight lines
in translation, geodesics in rotation), ``mink`` solves joint targets for them on the kinematics-only model from
``env.robot_mjcf()``, and the phase ends once the commands reached the goals, the measured TCPs (``env.ee_poses``
of the observed ``agent_pos``) are within ``tol`` and ``min_steps`` passed, or its optional ``done`` predicate
holds; or after ``max_steps`` (then the expert moves on regardless). Speeds, dwell times and grasp offsets are
randomised by the expert's rng for demonstration diversity.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import mink
import mujoco
import numpy as np

from gym_bimanual import robot

Goals = tuple[np.ndarray | None, np.ndarray | None]

NATURAL_CLOSING_AXIS = {"left": np.array([0.0, 1.0, 0.0]), "right": np.array([0.0, -1.0, 0.0])}
"""World direction of each TCP's y axis (finger closing axis) in the home pose."""


def grasp_rotation(arm: str, approach, closing) -> np.ndarray:
    """TCP rotation with x (finger direction) along ``approach`` and y (closing axis) along ``closing`` or its
    opposite, whichever is nearer the arm's home orientation (the gripper is symmetric)."""
    x = np.asarray(approach, float)
    x = x / np.linalg.norm(x)
    y = np.asarray(closing, float)
    y = y - x * (x @ y)
    y = y / np.linalg.norm(y)
    if y @ NATURAL_CLOSING_AXIS[arm] < 0:
        y = -y
    return np.column_stack([x, y, np.cross(x, y)])


INWARD = {"left": np.array([1.0, 0.0, 0.0]), "right": np.array([-1.0, 0.0, 0.0])}
"""World direction from each arm's base toward the table centre."""


def top_down(arm: str, closing_yaw: float, tilt: float = 0.0) -> np.ndarray:
    """TCP rotation pointing the fingers down, closing along the horizontal direction ``closing_yaw``; ``tilt``
    (radians) leans the fingers away from the arm's base (keeping the wrist back, out of the other arm's way)."""
    closing = np.array([np.cos(closing_yaw), np.sin(closing_yaw), 0.0])
    inward = np.cross(closing, [0.0, 0.0, 1.0])
    if inward @ INWARD[arm] < 0:
        inward = -inward
    approach = np.sin(tilt) * inward - np.cos(tilt) * np.array([0.0, 0.0, 1.0])
    return grasp_rotation(arm, approach, closing)


@dataclass
class Phase:
    """One segment of a scripted motion."""

    name: str
    """Label (for logs and tests)."""
    targets: Callable[[dict], Goals]
    """Maps the state (``privileged_state()`` plus the measured ``left_tcp``/``right_tcp`` 4x4 poses) at the phase
    start to (left, right) 4x4 TCP goals; ``None`` keeps the goal."""
    grippers: tuple[float | None, float | None] = (None, None)
    """Gripper commands (0 closed .. 1 open) during the phase; ``None`` keeps the previous command."""
    speed: float = 0.25
    """Cartesian speed (m/s) of the commanded TCPs."""
    tol: float = 0.01
    """Measured TCP position error (m) under which the goals count as reached."""
    min_steps: int = 0
    """Control steps to stay in the phase at least (e.g. for the gripper to close)."""
    max_steps: int = 60
    """Control steps after which the expert moves on regardless."""
    done: Callable[[dict], bool] | None = None
    """Optional completion test on the state, replacing the convergence test (checked after ``min_steps``)."""
    track: bool = False
    """Re-evaluate ``targets`` at every control step (to follow moving objects) instead of once."""


class BimanualIK:
    """Differential IK for both TCP sites on the kinematics-only arm model."""

    def __init__(self, mjcf: str, posture_cost: float = 1e-3, orientation_cost: float = 0.5):
        self.model = mujoco.MjModel.from_xml_string(mjcf)
        self.configuration = mink.Configuration(self.model)
        self.tasks = {
            arm: mink.FrameTask(robot.TCP_SITES[arm], "site", 1.0, orientation_cost, lm_damping=1e-2)
            for arm in robot.ARMS
        }
        self.posture = mink.PostureTask(self.model, cost=posture_cost)
        self.limits = [mink.ConfigurationLimit(self.model)]
        self._qadr = {
            arm: np.array([self.model.joint(j).qposadr[0] for j in robot.ARM_JOINTS[arm]]) for arm in robot.ARMS
        }

    def to_model_q(self, q14: np.ndarray) -> np.ndarray:
        q = np.zeros(self.model.nq)
        for arm in robot.ARMS:
            q[self._qadr[arm]] = q14[robot.ARM_INDICES[arm]]
        return q

    def solve(self, seed14: np.ndarray, goals: dict[str, np.ndarray], iterations: int = 12) -> np.ndarray:
        """Joint targets (14-D, grippers copied from ``seed14``) that bring the TCPs to ``goals`` (4x4 per arm)."""
        self.configuration.update(self.to_model_q(seed14))
        self.posture.set_target(self.to_model_q(robot.HOME_QPOS))
        for arm in robot.ARMS:
            self.tasks[arm].set_target(mink.SE3.from_matrix(goals[arm]))
        tasks = [*self.tasks.values(), self.posture]
        dt = 0.1
        for _ in range(iterations):
            velocity = mink.solve_ik(self.configuration, tasks, dt, solver="daqp", damping=1e-3, limits=self.limits)
            self.configuration.integrate_inplace(velocity, dt)
            if np.linalg.norm(velocity) * dt < 1e-5:
                break
        out = np.array(seed14, dtype=float)
        q = self.configuration.q
        for arm in robot.ARMS:
            out[robot.ARM_INDICES[arm]] = q[self._qadr[arm]]
        return out


def _step_toward(current: np.ndarray, goal: np.ndarray, max_dist: float, max_angle: float) -> np.ndarray:
    """Move a 4x4 pose toward ``goal`` by at most ``max_dist`` metres and ``max_angle`` radians."""
    delta = goal[:3, 3] - current[:3, 3]
    r_cur, r_goal = mink.SO3.from_matrix(current[:3, :3]), mink.SO3.from_matrix(goal[:3, :3])
    angle = np.linalg.norm((r_cur.inverse() @ r_goal).log())
    alpha = min(1.0, max_dist / max(np.linalg.norm(delta), 1e-9), max_angle / max(angle, 1e-9))
    out = np.eye(4)
    out[:3, 3] = current[:3, 3] + alpha * delta
    out[:3, :3] = r_cur.interpolate(r_goal, alpha).as_matrix()
    return out


class PhaseExpert:
    """Runs a list of phases on an env through its public API (``ee_poses``, ``privileged_state``, obs)."""

    angular_speed = 1.5
    """Largest rotation rate (rad/s) of the commanded TCPs."""

    def __init__(self, env, rng: np.random.Generator, phases: Callable[[], list[Phase]]):
        self.env = env.unwrapped
        self.rng = rng
        self._make_phases = phases
        self.ik = BimanualIK(self.env.robot_mjcf())
        self.dt = 1.0 / self.env.control_hz
        self.reset()

    def reset(self) -> None:
        self.phases = self._make_phases()
        self.index = -1
        self._q_cmd: np.ndarray | None = None
        self._cmd: dict[str, np.ndarray] = {}
        self._goal: dict[str, np.ndarray] = {}
        self._grip = [1.0, 1.0]
        self._steps = 0
        self._speed_scale = 1.0

    @property
    def phase(self) -> str:
        """Name of the current phase (``"done"`` after the last one)."""
        return self.phases[self.index].name if 0 <= self.index < len(self.phases) else "done"

    def _state(self) -> dict:
        state = dict(self.env.privileged_state())
        state.update({f"{arm}_tcp": self._measured[arm] for arm in robot.ARMS})
        return state

    def _set_goals(self, phase: Phase) -> None:
        for arm, goal in zip(robot.ARMS, phase.targets(self._state())):
            if goal is not None:
                self._goal[arm] = goal

    def _start(self, index: int) -> None:
        self.index = index
        self._steps = 0
        if index >= len(self.phases):
            return
        phase = self.phases[index]
        self._set_goals(phase)
        for i, g in enumerate(phase.grippers):
            if g is not None:
                self._grip[i] = g
        self._speed_scale = self.rng.uniform(0.8, 1.2)
        self._extra_dwell = int(self.rng.integers(0, 2))

    def _finished(self, phase: Phase) -> bool:
        if self._steps >= phase.max_steps:
            return True
        if self._steps < phase.min_steps + self._extra_dwell:
            return False
        if phase.done is not None:
            return phase.done(self._state())
        if not all(np.allclose(self._cmd[a], self._goal[a]) for a in robot.ARMS):
            return False
        return all(np.linalg.norm(self._measured[a][:3, 3] - self._goal[a][:3, 3]) < phase.tol for a in robot.ARMS)

    def __call__(self, obs) -> np.ndarray:
        q_obs = np.asarray(obs["agent_pos"], dtype=float)
        self._measured = dict(zip(robot.ARMS, self.env.ee_poses(q_obs)))
        if self._q_cmd is None:
            self._q_cmd = q_obs.copy()
            self._cmd = {a: self._measured[a].copy() for a in robot.ARMS}
            self._goal = {a: self._measured[a].copy() for a in robot.ARMS}
            self._start(0)
        while self.index < len(self.phases) and self._finished(self.phases[self.index]):
            self._start(self.index + 1)
        if self.index < len(self.phases):
            phase = self.phases[self.index]
            if phase.track and self._steps > 0:
                self._set_goals(phase)
            speed = phase.speed * self._speed_scale * self.dt
            for arm in robot.ARMS:
                self._cmd[arm] = _step_toward(self._cmd[arm], self._goal[arm], speed, self.angular_speed * self.dt)
            self._steps += 1
        self._q_cmd = self.ik.solve(self._q_cmd, self._cmd)
        action = self._q_cmd.copy()
        action[list(robot.GRIPPER_INDICES)] = self._grip
        return action.astype(np.float32)


@dataclass
class Rollout:
    """Outcome of one scripted episode."""

    success: bool
    """``info["is_success"]`` at the end of the episode."""
    steps: int
    """Control steps taken."""
    stage: int
    """Stages reached."""
    final_phase: str
    """The expert's phase when the episode ended."""


def rollout(env, expert, seed: int) -> Rollout:
    """Run ``expert`` on ``env`` (a registered, time-limited env) from ``env.reset(seed=seed)`` to the episode end."""
    expert.reset()
    obs, info = env.reset(seed=seed)
    steps = 0
    while True:
        obs, _, terminated, truncated, info = env.step(expert(obs))
        steps += 1
        if terminated or truncated:
            return Rollout(bool(info["is_success"]), steps, int(info["stage"]), expert.phase)
