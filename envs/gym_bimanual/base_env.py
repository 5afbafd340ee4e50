"""Base Gymnasium environment shared by the four bimanual tasks.

A task subclasses :class:`BimanualEnv` (or :class:`PlacingEnv`, for a task that ends by placing an object on the
target disc) and implements four hooks: ``_add_objects(spec)`` (edit the scene before compilation),
``_reset_objects(rng)`` (randomise object poses in ``self.data``), ``_evaluate()`` (a :class:`TaskStatus`) and
``privileged_state()`` (object poses for scripted experts); its difficulty dataclass extends :class:`Difficulty`
(or :class:`PlacingDifficulty`). The pieces the tasks share are helpers here: free bodies (``add_free_body``,
``add_object_box``, ``_spawn``), the target disc (``add_target_disc``, ``_place_target``, ``target_pos``), grasp
and touch tests (``_arm_grasps``, ``_arm_touches``), the stage ladder (``stage_ladder``, ``_ladder_status``),
shaping (``closeness``, ``_reach_progress``) and the fall check (``_fell``).

Control: an action is a 14-D vector of absolute joint-position targets (``robot`` module layout). Values outside
the joint limits (gripper outside [0, 1]) are clipped to them; a non-finite entry raises ``ValueError`` naming the
bad indices. Each new target is ramped linearly from the previous one over the ``n_substeps`` physics steps of
the control period (a zero-order hold makes the arms lag and miss precise targets).

Episodes end (``terminated``) on success held for the task's ``hold_steps`` control steps, or on failure (an
object fell off the table); ``truncated`` comes from the ``TimeLimit`` wrapper (``max_episode_steps`` at
registration). ``info`` has ``is_success``, ``stage`` (stages reached so far this episode, out of
``num_stages``) and ``relative_pose_error`` where the task defines one. Reward (staged):
``(stage + progress) / (num_stages + 1)`` with the current stage and a shaping ``progress`` in [0, 1) toward the
next one; 1.0 once success has held for ``hold_steps``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any, ClassVar

import gymnasium as gym
import mujoco
import numpy as np

from gym_bimanual import constants, robot
from gym_bimanual.constants import WORKSPACE_BOX
from gym_bimanual.geometry import mujoco_utils, pose, quat_from_yaw
from gym_bimanual.perturbations import Perturbations

try:  # the sensors package is optional: state-only environments work without it
    from gym_bimanual.sensors import MODALITIES, SensorConfig, SensorSuite
    from gym_bimanual.sensors.cameras import CameraRig
except ImportError as _sensor_import_error:  # pragma: no cover - depends on the checkout
    SensorConfig = SensorSuite = CameraRig = None
    MODALITIES = ()
    _SENSOR_IMPORT_ERROR = _sensor_import_error
else:
    _SENSOR_IMPORT_ERROR = None

FALL_HEIGHT = -0.1
"""An object whose centre drops below this height (m) has fallen off the table: the episode fails."""
SETTLE_STEPS = 100
"""Physics steps run at reset so objects settle on the table before the first observation."""
LIFTED = 0.04
"""Height (m) above its resting height at which an object counts as lifted."""
RESTING = 0.005
"""Height (m) above its resting height below which an object counts as resting on the table."""
OBJECT_FRICTION = (1.0, 0.005, 0.0001)
"""Sliding, torsional and rolling friction of the graspable objects' geoms."""
TARGET_BODY = "target"
"""Name of the target disc's (mocap) body."""
TARGET_RADIUS = 0.05
"""Radius (m) of the target disc."""
TARGET_HALF_THICKNESS = 0.0005
"""Half thickness (m) of the target disc; its centre sits this high above the table."""


@dataclass
class TaskStatus:
    """What a task reports after each control step."""

    stage: int
    """Stages completed (0 .. num_stages) judged on the current state."""
    success: bool
    """Whether the strict goal condition holds now."""
    progress: float = 0.0
    """Shaping toward the next stage, in [0, 1]."""
    failed: bool = False
    """Whether the episode is lost (e.g. an object fell off the table)."""
    extra: dict[str, Any] = field(default_factory=dict)
    """Additional ``info`` entries (e.g. ``relative_pose_error``)."""


@dataclass(frozen=True)
class Difficulty:
    """The difficulty field every task has; a task's difficulty dataclass extends it."""

    hold_steps: int = 3
    """Consecutive control steps the success condition must hold."""


@dataclass(frozen=True)
class PlacingDifficulty(Difficulty):
    """The difficulty fields of a :class:`PlacingEnv` task."""

    place_on_target: bool = False
    """Whether success needs the object placed on the target (stage 4) rather than just reaching stage 3."""
    target_tolerance: float = 0.05
    """Largest xy distance (m) of the object's centre from the target centre that counts as placed."""


def closeness(distance):
    """Shaping progress ``exp(-5 d)`` toward a goal ``d`` metres away: 1 at the goal, 0.37 at 20 cm."""
    return np.exp(-5.0 * distance)


def resolve_difficulty(presets: dict[str, Difficulty], difficulty: str | dict) -> Difficulty:
    """A preset name (``easy``/``medium``/``hard``) or a dict of field overrides on top of ``easy``."""
    if isinstance(difficulty, str):
        if difficulty not in presets:
            raise ValueError(f"unknown difficulty {difficulty!r}; expected one of {sorted(presets)} or a dict")
        return presets[difficulty]
    if isinstance(difficulty, dict):
        base = presets["easy"]
        known = {f.name for f in dataclasses.fields(base)}
        unknown = sorted(set(difficulty) - known)
        if unknown:
            raise ValueError(f"unknown difficulty fields {unknown}; {type(base).__name__} has {sorted(known)}")
        return dataclasses.replace(base, **difficulty)
    raise TypeError(f"difficulty must be a preset name or a dict, got {type(difficulty).__name__}")


class BimanualEnv(gym.Env):
    """Two ViperX 300 s arms at a table; subclasses add the task (objects, reset, success)."""

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": 10}
    task_description: str = ""
    num_stages: int = 1
    main_body: str = ""
    """The task's main object (the default body of the ``push`` perturbation)."""
    difficulty_presets: ClassVar[dict[str, Difficulty]] = {}

    def __init__(
        self,
        cameras: tuple[str, ...] = constants.CAMERAS,
        image_size: tuple[int, int] = constants.IMAGE_SIZE,
        modalities: tuple[str, ...] = MODALITIES,
        num_points: int = constants.NUM_POINTS,
        workspace_box: tuple[tuple[float, float, float], tuple[float, float, float]] = WORKSPACE_BOX,
        control_hz: float = constants.CONTROL_HZ,
        difficulty: str | dict = "easy",
        perturbations: dict | None = None,
        render_mode: str | None = "rgb_array",
        render_size: tuple[int, int] = constants.RENDER_SIZE,
        environment_state: bool = False,
    ):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be 'rgb_array' or None, got {render_mode!r}")
        if control_hz <= 0:
            raise ValueError(f"control_hz must be positive, got {control_hz}")
        self.render_mode = render_mode
        self.render_size = tuple(int(x) for x in render_size)
        if len(self.render_size) != 2 or min(self.render_size) <= 0:
            raise ValueError(f"render_size must be (height, width) > 0, got {render_size}")
        self.environment_state = environment_state
        self.difficulty = resolve_difficulty(self.difficulty_presets, difficulty)
        self.control_hz = float(control_hz)
        self.modalities = tuple(modalities)
        self.cameras = tuple(cameras)
        self.image_size = tuple(image_size)

        spec = robot.build_scene()
        spec.visual.global_.offheight = max(spec.visual.global_.offheight, self.render_size[0])
        spec.visual.global_.offwidth = max(spec.visual.global_.offwidth, self.render_size[1])
        self._add_objects(spec)
        self._sensor_config = None
        if self.modalities:
            if SensorSuite is None:
                raise ImportError(
                    f"modalities {self.modalities} need the gym_bimanual.sensors package, which failed to import "
                    f"({_SENSOR_IMPORT_ERROR}); pass modalities=() for a state-only environment"
                )
            self._sensor_config = SensorConfig(
                cameras=self.cameras,
                image_size=self.image_size,
                modalities=self.modalities,
                num_points=num_points,
                workspace_box=workspace_box,
            )
            SensorSuite.attach(spec, self._sensor_config)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self._scratch = mujoco.MjData(self.model)
        self.sensors = SensorSuite(self.model, self._sensor_config) if self._sensor_config else None
        self._renderer = None

        self.n_substeps = max(1, round(1.0 / (self.control_hz * self.model.opt.timestep)))
        self.names = mujoco_utils.MujocoModelNames(self.model)
        """Name <-> id maps of the compiled model (bodies, joints, geoms, sites, cameras, actuators, sensors)."""
        qpos_of = {name: self.model.jnt_qposadr[i] for name, i in self.names.joint_name2id.items()}
        ctrl_of = self.names.actuator_name2id
        self._arm_qpos = {a: [qpos_of[j] for j in robot.ARM_JOINTS[a]] for a in robot.ARMS}
        self._arm_ctrl = {a: [ctrl_of[j] for j in robot.ARM_JOINTS[a]] for a in robot.ARMS}
        self._finger_qpos = {a: [qpos_of[j] for j in robot.FINGER_JOINTS[a]] for a in robot.ARMS}
        self._finger_ctrl = {a: [ctrl_of[j] for j in robot.FINGER_JOINTS[a]] for a in robot.ARMS}
        self._finger_geoms = {f: self._body_geoms(f) for f in robot.FINGER_BODIES}

        low, high = np.zeros(robot.ACTION_DIM), np.ones(robot.ACTION_DIM)
        for arm in robot.ARMS:
            ranges = np.array([self.model.joint(j).range for j in robot.ARM_JOINTS[arm]])
            low[robot.ARM_INDICES[arm]], high[robot.ARM_INDICES[arm]] = ranges[:, 0], ranges[:, 1]
        self._joint_low, self._joint_high = low, high  # float64: clipping to the float32 bounds could overshoot
        self.action_space = gym.spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)
        spaces = {"agent_pos": gym.spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)}
        if environment_state:
            spaces["environment_state"] = spaces["agent_pos"]
        if self.sensors is not None:
            spaces.update(self.sensors.observation_space())
        self.observation_space = gym.spaces.Dict(spaces)

        self._perturbations = None
        if perturbations:
            self._perturbations = Perturbations(perturbations, None, default_push_body=self.main_body)
        self._target = robot.HOME_QPOS.copy()
        self._step_count = 0
        self._stage = 0
        self._success_streak = 0

    # ----------------------------------------------------------------------------------------- task hooks
    def _add_objects(self, spec: mujoco.MjSpec) -> None:
        raise NotImplementedError

    def _reset_objects(self, rng: np.random.Generator) -> None:
        raise NotImplementedError

    def _evaluate(self) -> TaskStatus:
        raise NotImplementedError

    def privileged_state(self) -> dict[str, np.ndarray]:
        """Object poses (world frame) for scripted experts only; policies must not read it."""
        raise NotImplementedError

    # ----------------------------------------------------------------------------------------- robot state
    def joint_positions(self) -> np.ndarray:
        """Current 14-D robot state in the action layout (float64)."""
        q = np.empty(robot.ACTION_DIM)
        for arm, gi in zip(robot.ARMS, robot.GRIPPER_INDICES):
            q[robot.ARM_INDICES[arm]] = self.data.qpos[self._arm_qpos[arm]]
            q[gi] = robot.finger_to_gripper(self.data.qpos[self._finger_qpos[arm]].mean())
        return q

    def _set_joint_positions(self, data: mujoco.MjData, q: np.ndarray) -> None:
        for arm, gi in zip(robot.ARMS, robot.GRIPPER_INDICES):
            data.qpos[self._arm_qpos[arm]] = q[robot.ARM_INDICES[arm]]
            data.qpos[self._finger_qpos[arm]] = robot.gripper_to_finger(q[gi])

    def _set_ctrl(self, q: np.ndarray) -> None:
        for arm, gi in zip(robot.ARMS, robot.GRIPPER_INDICES):
            self.data.ctrl[self._arm_ctrl[arm]] = q[robot.ARM_INDICES[arm]]
            self.data.ctrl[self._finger_ctrl[arm]] = robot.gripper_to_finger(q[gi])

    def ee_poses(self, joint_positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World-frame 4x4 TCP poses ``(T_left, T_right)`` for a 14-D joint vector (computed by MuJoCo on a
        scratch ``MjData``; the simulation is not touched)."""
        q = np.asarray(joint_positions, dtype=float)
        if q.shape != (robot.ACTION_DIM,):
            raise ValueError(f"joint_positions must have shape ({robot.ACTION_DIM},), got {q.shape}")
        self._set_joint_positions(self._scratch, q)
        mujoco.mj_kinematics(self.model, self._scratch)
        return self._tcp_pose(self._scratch, "left"), self._tcp_pose(self._scratch, "right")

    def tcp_pose(self, arm: str) -> np.ndarray:
        """Current world-frame 4x4 pose of an arm's TCP site in the simulation."""
        return self._tcp_pose(self.data, arm)

    def _tcp_pose(self, data: mujoco.MjData, arm: str) -> np.ndarray:
        site = robot.TCP_SITES[arm]
        rotation = mujoco_utils.get_site_xmat(self.model, data, site)
        return pose(rotation, mujoco_utils.get_site_xpos(self.model, data, site))

    def camera_geometry(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Per observed camera at the current state: OpenCV intrinsics K (3, 3) at ``image_size`` and the
        world-from-camera pose (4, 4) in OpenCV axes (what lifts a pixel of ``pixels`` / ``depth`` to the world)."""
        if self.sensors is None:
            raise ValueError("camera_geometry() needs a camera modality; this environment observes the state only")
        return self.sensors.camera_geometry(self.data)

    @staticmethod
    def robot_mjcf() -> str:
        """Kinematics-only MJCF of the two arms (see :func:`gym_bimanual.robot.robot_mjcf`)."""
        return robot.robot_mjcf()

    # ----------------------------------------------------------------------------------------- helpers for tasks
    @staticmethod
    def add_free_body(spec: mujoco.MjSpec, name: str) -> mujoco.MjsBody:
        """A new world body ``name`` with a free joint ``<name>/free`` (what ``_place_free_body`` sets)."""
        body = spec.worldbody.add_body(name=name)
        body.add_freejoint(name=f"{name}/free")
        return body

    @staticmethod
    def add_object_box(body: mujoco.MjsBody, part: str, half_size, mass: float, rgba, pos=(0.0, 0.0, 0.0)) -> None:
        """A graspable box geom ``<body>/<part>`` (half sizes and position in the body frame, m; a 4-D friction cone
        with ``OBJECT_FRICTION``)."""
        body.add_geom(
            name=f"{body.name}/{part}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=half_size,
            pos=pos,
            mass=mass,
            rgba=rgba,
            condim=4,
            friction=OBJECT_FRICTION,
        )

    @staticmethod
    def add_target_disc(spec: mujoco.MjSpec, radius: float = TARGET_RADIUS) -> None:
        """A green disc on the table (mocap body ``target``, no collisions), placed by ``_place_target``."""
        target = spec.worldbody.add_body(name=TARGET_BODY, mocap=True)
        target.add_geom(
            name=f"{TARGET_BODY}/disc",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[radius, TARGET_HALF_THICKNESS, 0],
            contype=0,
            conaffinity=0,
            rgba=[0.2, 0.8, 0.3, 1],
        )

    @staticmethod
    def _sample_xy(rng: np.random.Generator, centre, xy_range) -> np.ndarray:
        """``centre`` plus a uniform offset in ``[-xy_range, xy_range]`` per axis (m)."""
        return np.asarray(centre) + rng.uniform(-1, 1, 2) * np.asarray(xy_range)

    @classmethod
    def _sample_planar_pose(
        cls, rng: np.random.Generator, centre, xy_range, yaw_range_deg: float
    ) -> tuple[np.ndarray, float]:
        """A random ``(xy, yaw)``: xy as ``_sample_xy``, yaw (rad) uniform in ``+-yaw_range_deg`` degrees."""
        xy = cls._sample_xy(rng, centre, xy_range)
        return xy, float(np.deg2rad(rng.uniform(-yaw_range_deg, yaw_range_deg)))

    def _place_free_body(self, name: str, xy, z: float, yaw: float) -> None:
        """Set body ``name``'s free joint to position ``(x, y, z)`` and heading ``yaw`` (rad) about world z."""
        mujoco_utils.set_joint_qpos(self.model, self.data, f"{name}/free", [xy[0], xy[1], z, *quat_from_yaw(yaw)])

    def _spawn(self, rng: np.random.Generator, name: str, centre, xy_range, yaw_range_deg: float, z: float):
        """Place body ``name`` at a random planar pose (``_sample_planar_pose``) at height ``z``; returns the
        ``(xy, yaw)`` drawn."""
        xy, yaw = self._sample_planar_pose(rng, centre, xy_range, yaw_range_deg)
        self._place_free_body(name, xy, z, yaw)
        return xy, yaw

    def _place_target(self, xy) -> None:
        """Move the target disc's centre to ``xy`` on the table."""
        mujoco_utils.set_mocap_pos(self.model, self.data, TARGET_BODY, [xy[0], xy[1], TARGET_HALF_THICKNESS])

    def target_pos(self) -> np.ndarray:
        """World position (3,) of the target disc's centre."""
        return self.data.body(TARGET_BODY).xpos.copy()

    @staticmethod
    def stage_ladder(*rungs: tuple[bool, int, float]) -> tuple[int, float]:
        """``(stage, progress)`` of the first rung ``(condition, stage, progress)`` whose condition holds; rungs go
        from the highest stage down, the last one (stage 0) with condition ``True``."""
        for condition, stage, progress in rungs:
            if condition:
                return stage, float(progress)
        raise ValueError("no rung of the stage ladder holds: the last rung must have condition True")

    def _ladder_status(
        self, *rungs: tuple[bool, int, float], failed: bool, extra: dict[str, Any], success: bool | None = None
    ) -> TaskStatus:
        """The :class:`TaskStatus` of the ``stage_ladder`` rung that holds; ``success`` defaults to being at the
        last stage (``num_stages``)."""
        stage, progress = self.stage_ladder(*rungs)
        if success is None:
            success = stage == self.num_stages
        return TaskStatus(stage=stage, success=success, progress=progress, failed=failed, extra=extra)

    def _reach_progress(self, *targets: tuple[str, np.ndarray]) -> float:
        """Shaping toward grasps: ``closeness`` of the mean distance (m) of each ``(arm, point)``'s TCP from its
        point."""
        reach = [np.linalg.norm(self.tcp_pose(arm)[:3, 3] - point) for arm, point in targets]
        return float(closeness(np.mean(reach)))

    def _fell(self, *bodies: str) -> bool:
        """Whether any of ``bodies`` has dropped below ``FALL_HEIGHT`` (off the table)."""
        return bool(min(self.data.body(b).xpos[2] for b in bodies) < FALL_HEIGHT)

    def body_pose(self, name: str) -> np.ndarray:
        """``[x, y, z, qw, qx, qy, qz]`` of a body in the world frame."""
        body = self.data.body(name)
        return np.concatenate([body.xpos, body.xquat])

    def _geoms_touch(self, geoms_a: set[int], geoms_b: set[int]) -> bool:
        for c in self.data.contact[: self.data.ncon]:
            if (c.geom1 in geoms_a and c.geom2 in geoms_b) or (c.geom2 in geoms_a and c.geom1 in geoms_b):
                return True
        return False

    def _body_geoms(self, *bodies: str) -> set[int]:
        ids = {self.names.body_name2id[b] for b in bodies}
        return {g for g in range(self.model.ngeom) if self.model.geom_bodyid[g] in ids}

    def _finger_touches(self, arm: str, object_geoms: set[int]) -> Iterator[bool]:
        """Per finger of ``arm`` (lazily): whether it touches ``object_geoms``."""
        fingers = [b for b in robot.FINGER_BODIES if b.startswith(f"{arm}/")]
        return (self._geoms_touch(self._finger_geoms[f], object_geoms) for f in fingers)

    def _arm_grasps(self, arm: str, object_geoms: set[int]) -> bool:
        """Whether both fingers of ``arm`` touch ``object_geoms``."""
        return all(self._finger_touches(arm, object_geoms))

    def _arm_touches(self, arm: str, object_geoms: set[int]) -> bool:
        """Whether either finger of ``arm`` touches ``object_geoms``."""
        return any(self._finger_touches(arm, object_geoms))

    # ----------------------------------------------------------------------------------------- gym API
    def _validate_action(self, action) -> np.ndarray:
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (robot.ACTION_DIM,):
            raise ValueError(f"action must have shape ({robot.ACTION_DIM},), got {a.shape}")
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise ValueError(f"action has non-finite values (NaN or inf) at indices {bad.tolist()}")
        return np.clip(a, self._joint_low, self._joint_high)

    def _observe(self) -> dict[str, Any]:
        obs: dict[str, Any] = {
            "agent_pos": np.clip(
                self.joint_positions(),
                self.observation_space["agent_pos"].low,
                self.observation_space["agent_pos"].high,
            ).astype(np.float32)
        }
        if self.sensors is not None:
            excluded = self._perturbations.excluded_pixels(self.image_size) if self._perturbations else None
            obs.update(self.sensors.observe(self.model, self.data, excluded_pixels=excluded))
        if self._perturbations is not None:
            obs = self._perturbations.on_observation(obs)
        if self.environment_state:
            obs["environment_state"] = obs["agent_pos"].copy()
        return obs

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        mujoco.mj_resetData(self.model, self.data)
        self._target = robot.HOME_QPOS.copy()
        self._set_joint_positions(self.data, self._target)
        self._set_ctrl(self._target)
        self._reset_objects(self.np_random)
        if self._perturbations is not None:
            self._perturbations.on_reset(self.model, self.data, self.np_random)
        mujoco.mj_forward(self.model, self.data)
        for _ in range(SETTLE_STEPS):
            mujoco.mj_step(self.model, self.data)
        mujoco.mj_forward(self.model, self.data)
        self._step_count = 0
        self._stage = 0
        self._success_streak = 0
        status = self._evaluate()
        return self._observe(), self._info(status)

    def step(self, action):
        target = self._validate_action(action)
        previous = self._target
        for k in range(1, self.n_substeps + 1):
            self._set_ctrl(previous + (target - previous) * (k / self.n_substeps))
            if self._perturbations is not None:
                self._perturbations.on_step(self.model, self.data, self._step_count)
            mujoco.mj_step(self.model, self.data)
        mujoco.mj_forward(self.model, self.data)  # positions, contacts and sensors of the final state
        self._target = target
        self._step_count += 1
        status = self._evaluate()
        self._stage = max(self._stage, status.stage)
        self._success_streak = self._success_streak + 1 if status.success else 0
        success = self._success_streak >= self.difficulty.hold_steps
        if success:
            reward = 1.0
        else:
            reward = (status.stage + float(np.clip(status.progress, 0.0, 0.999))) / (self.num_stages + 1)
        terminated = success or status.failed
        return self._observe(), float(reward), bool(terminated), False, self._info(status, success)

    def _info(self, status: TaskStatus, success: bool = False) -> dict[str, Any]:
        return {"is_success": bool(success), "stage": int(self._stage), "failed": bool(status.failed), **status.extra}

    def render(self):
        """uint8 ``(*render_size, 3)`` view from the ``RENDER_CAMERA`` (evaluation videos), drawn by a renderer of
        its own: the observed images keep ``image_size``."""
        if self.render_mode is None:
            return None
        if self._renderer is None:
            if CameraRig is None:
                raise ImportError(
                    f"render() needs gym_bimanual.sensors, which failed to import ({_SENSOR_IMPORT_ERROR})"
                )
            self._renderer = CameraRig(self.model, (), self.render_size)
        return self._renderer.render_view(self.data, constants.RENDER_CAMERA)

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self.sensors is not None:
            self.sensors.close()
            self.sensors = None


class PlacingEnv(BimanualEnv):
    """A task whose stage 3 is a goal reached with an object held (the bar handed over, the cube retrieved) and
    whose stage 4, with the difficulty's ``place_on_target``, rests that object on the target disc: its centre
    within ``target_tolerance`` of the target's in xy, its bottom less than ``RESTING`` above the table. Success is
    the stage-3 goal on the current state, or with ``place_on_target`` the object placed. ``info`` has
    ``target_error``, the xy distance (m) of the object's centre from the target's."""

    @property
    def num_stages(self) -> int:
        return 4 if self.difficulty.place_on_target else 3

    def _placing_status(
        self,
        *rungs: tuple[bool, int, float],
        reached_now: bool,
        reached: bool,
        position: np.ndarray,
        height: float,
        failed: bool,
        extra: dict[str, Any],
        placeable: bool = True,
    ) -> TaskStatus:
        """Status from the ladder's rungs for stages 2 .. 0 under the two placing rungs: ``reached_now`` (the
        stage-3 goal holds now), ``reached`` (it held at some step of this episode), the object's ``position``
        (world xy first) and ``height`` of its bottom above the table, and ``placeable`` (the task's further
        conditions for counting as placed)."""
        d = self.difficulty
        target_error = float(np.linalg.norm(position[:2] - self.target_pos()[:2]))
        placed = reached and target_error <= d.target_tolerance and height < RESTING and placeable
        return self._ladder_status(
            (d.place_on_target and placed, 4, 0.0),
            (reached, 3, closeness(target_error)),
            *rungs,
            failed=failed,
            extra={"target_error": target_error, **extra},
            success=placed if d.place_on_target else reached_now,
        )
