"""Teleoperated recording of a gym_bimanual task as LeRobotDataset episodes (`hemidiff-record`).

The leader is any joint-space LeRobot teleoperator whose action has the `bi_gello` keys (`--teleop.type=bi_gello`
on hardware), or, without `--teleop`, a virtual GELLO (`lerobot_hemidiff.teleop.virtual_gello`) driven by the task's
scripted expert or by a recorded (T, 14) trajectory (`--source=path.npy`), read through the same tick
quantisation, smoothing, latency and noise as a physical leader. Every observation modality the env produces is
written (through `lerobot_hemidiff.dataset_writer`).

Controls (`--controls=keyboard`, single keys in the terminal): `s` start an episode, `e` end and save it,
`r` re-record it (drop and start again), `d` discard it, `q` quit (an unsaved episode is dropped). An episode also
ends, and is saved, when the env terminates or truncates. `--controls=auto` starts every episode at once and
saves it when the env ends it (unsuccessful ones only with `--save_failed=true`).

Crash safety: an episode is buffered in memory while it is recorded, so the dataset on disk is not touched until
it is saved; the save itself goes through `DemoWriter` (one finalised LeRobot session per episode plus a journal
that rolls back a save killed half-way the next time the dataset is opened) with Ctrl-C held off. A crash, SIGKILL
or Ctrl-C therefore never damages the episodes already saved. Running again on the same `--root` appends, and
continues the reset seeds after the attempts already journaled.
"""

import contextlib
import copy
import os
import select
import signal
import sys
import tempfile
import termios
import time
import tty
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np
from gym_bimanual import constants
from lerobot.teleoperators.config import TeleoperatorConfig

from lerobot_hemidiff.dataset_writer import DemoWriter
from lerobot_hemidiff.teleop.config_bi_gello import BIMANUAL_ACTION_NAMES
from lerobot_hemidiff.teleop.safety import (
    DEFAULT_MAX_START_DELTA,
    DEFAULT_RAMP_STEPS,
    LeaderFollowerMismatchError,
    StartRamp,
    check_alignment,
)
from lerobot_hemidiff.teleop.virtual_gello import VirtualGello, VirtualGelloConfig

COMMANDS = ("start", "save", "rerecord", "discard", "quit")
"""What the operator can ask for; `poll` returns one of these or None."""

KEYS = {"s": "start", "e": "save", "r": "rerecord", "d": "discard", "q": "quit"}
"""Terminal key -> command."""


@dataclass
class RecordConfig:
    """hemidiff-record options (draccus: `--root=DIR --env_id=... --teleop.type=bi_gello ...`)."""

    root: Path
    """Dataset directory: created if absent, appended to if it holds a dataset."""
    repo_id: str = "local/gym_bimanual_teleop"
    """Dataset repo id written into its metadata (nothing is uploaded)."""
    env_id: str = "gym_bimanual/LiftTray-v0"
    """Gymnasium id of the task."""
    num_episodes: int = 10
    """Episodes to save in this session."""
    max_steps: int | None = None
    """Control steps per episode at most (default: the task's max_episode_steps)."""
    difficulty: str = "easy"
    """Task difficulty preset."""
    modalities: list[str] | None = None
    """Observation modalities to simulate and record (state is always recorded); None: every one the env has."""
    cameras: list[str] = field(default_factory=lambda: list(constants.CAMERAS))
    """Cameras to render (for rgb, point clouds and semantics)."""
    image_size: list[int] = field(default_factory=lambda: list(constants.IMAGE_SIZE))
    """Camera image height and width."""
    num_points: int = constants.NUM_POINTS
    """Points per point cloud."""
    seed: int = 0
    """Seed of the first episode's reset; attempt k uses seed + k. Also seeds the scripted operator."""
    task: str | None = None
    """Language instruction stored with each frame (default: the env's task_description)."""
    teleop: TeleoperatorConfig | None = None
    """A real joint-space leader (e.g. `--teleop.type=bi_gello`); absent = the virtual GELLO below."""
    source: str = "scripted"
    """What drives the virtual GELLO: `scripted` (the task's expert) or a .npy file of (T, 14) joint targets."""
    virtual: VirtualGelloConfig = field(default_factory=VirtualGelloConfig)
    """Simulated leader settings (latency, noise, smoothing, safety)."""
    controls: str = "keyboard"
    """`keyboard` (keys in this terminal) or `auto` (start at once, save when the env ends the episode)."""
    save_failed: bool = False
    """With auto controls: also keep episodes whose final info has is_success False."""
    dino_weights: str | None = None
    """With `dino` in `modalities`: DINOv2 weights, a local directory or hub id (default: those of the root's
    projection; a new root fits one on the first frame of the next 10 seeds, `lerobot_hemidiff.perception.dino`)."""
    dino_channels: int = 3
    """PCA channels per point kept from the DINO features."""
    dino_allow_download: bool = False
    """Let a hub id download (default: the local Hugging Face cache only)."""

    def __post_init__(self) -> None:
        if self.controls not in ("keyboard", "auto"):
            raise ValueError(f"controls must be 'keyboard' or 'auto', got {self.controls!r}")
        if self.num_episodes < 1:
            raise ValueError(f"num_episodes must be >= 1, got {self.num_episodes}")
        if self.teleop is None and self.source != "scripted" and not self.source.endswith(".npy"):
            raise ValueError(f"source must be 'scripted' or a .npy file, got {self.source!r}")


# ------------------------------------------------------------------------------------------------- controls
class Controls(Protocol):
    """Where start/stop/re-record/discard/quit commands come from."""

    def poll(self, recording: bool) -> str | None:
        """The next command (one of `COMMANDS`) or None; never blocks for long."""


class KeyboardControls:
    """Single key presses in the controlling terminal (cbreak mode while recording)."""

    def __init__(self, stream=sys.stdin):
        if not stream.isatty():
            raise RuntimeError("keyboard controls need an interactive terminal; use --controls=auto otherwise")
        self.stream = stream
        self._saved = termios.tcgetattr(stream)
        tty.setcbreak(stream)
        print("Keys: s start, e end+save, r re-record, d discard, q quit", flush=True)

    def poll(self, recording: bool) -> str | None:
        ready, _, _ = select.select([self.stream], [], [], 0.0 if recording else 0.1)
        if not ready:
            return None
        key = os.read(self.stream.fileno(), 1).decode(errors="replace")  # unbuffered: select sees what is left
        return KEYS.get(key.lower())

    def close(self) -> None:
        termios.tcsetattr(self.stream, termios.TCSADRAIN, self._saved)


class AutoControls:
    """Starts every episode immediately and never interrupts one."""

    def poll(self, recording: bool) -> str | None:
        return None if recording else "start"


class ScriptedControls:
    """Commands from a list, one per poll (None = no key); once exhausted: no key while recording, else quit."""

    def __init__(self, commands: list[str | None]):
        unknown = [c for c in commands if c is not None and c not in COMMANDS]
        if unknown:
            raise ValueError(f"unknown commands {unknown}; expected {COMMANDS}")
        self.commands = list(commands)

    def poll(self, recording: bool) -> str | None:
        if self.commands:
            return self.commands.pop(0)
        return None if recording else "quit"


# ------------------------------------------------------------------------------------------------- operators
class ScriptedOperator:
    """The virtual operator follows the task's scripted expert, closed loop on the observation."""

    def __init__(self, env, rng: np.random.Generator):
        from gym_bimanual.scripted import make_expert

        self.expert = make_expert(env, rng)

    def reset(self) -> None:
        self.expert.reset()

    def __call__(self, obs: dict) -> np.ndarray:
        return np.asarray(self.expert(obs), dtype=np.float64)


class ReplayOperator:
    """The virtual operator replays a recorded (T, 14) trajectory, holding its last pose once it runs out."""

    def __init__(self, trajectory: np.ndarray):
        trajectory = np.asarray(trajectory, dtype=np.float64)
        if trajectory.ndim != 2 or trajectory.shape[1] != len(BIMANUAL_ACTION_NAMES) or len(trajectory) == 0:
            raise ValueError(f"a replayed trajectory must be (T, {len(BIMANUAL_ACTION_NAMES)}), got {trajectory.shape}")
        self.trajectory = trajectory
        self.t = 0

    def reset(self) -> None:
        self.t = 0

    def __call__(self, obs: dict) -> np.ndarray:
        pose = self.trajectory[min(self.t, len(self.trajectory) - 1)]
        self.t += 1
        return pose


# ------------------------------------------------------------------------------------------------- leader
def leader_vector(action: dict[str, float]) -> np.ndarray:
    """A teleoperator's action dict -> the env's (14,) action in the ALOHA order; names missing keys."""
    missing = [k for k in BIMANUAL_ACTION_NAMES if k not in action]
    if missing:
        raise KeyError(f"the teleoperator's action lacks {missing}; hemidiff-record needs the bi_gello keys")
    return np.array([action[k] for k in BIMANUAL_ACTION_NAMES], dtype=np.float64)


def start_leader(teleop, follower: np.ndarray) -> StartRamp | None:
    """Start-up safety check against the follower's pose; returns a ramp when the teleoperator has none of its own.

    A teleoperator whose `send_feedback` takes the follower's positions (`bi_gello`) checks and ramps itself;
    any other gets `check_alignment` and a `StartRamp` here. Raises `LeaderFollowerMismatchError`.
    """
    follower_dict = dict(zip(BIMANUAL_ACTION_NAMES, follower.tolist(), strict=True))
    try:
        teleop.send_feedback(follower_dict)
        return None
    except NotImplementedError:
        leader = dict(zip(BIMANUAL_ACTION_NAMES, leader_vector(teleop.get_action()).tolist(), strict=True))
        check_alignment(leader, follower_dict, DEFAULT_MAX_START_DELTA)
        return StartRamp(follower, DEFAULT_RAMP_STEPS)


@contextlib.contextmanager
def sigint_deferred() -> Iterator[None]:
    """Hold a Ctrl-C that arrives inside the block and raise it (KeyboardInterrupt) once the block is done."""
    received: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda signum, _frame: received.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if received:
        raise KeyboardInterrupt


# ------------------------------------------------------------------------------------------------- recording
@dataclass
class Episode:
    """One recorded attempt: observations, the actions sent, and how it ended."""

    frames: list[tuple[dict, np.ndarray]]
    """(observation, action) pairs, the action being what was sent after that observation."""
    outcome: str
    """`save`, `rerecord`, `discard` or `quit`."""
    success: bool
    """The env's final `info["is_success"]`."""


def run_episode(env, teleop, controls: Controls, seed: int, max_steps: int, operator=None, virtual=None, fps=None):
    """Reset `env`, check the leader against the follower, then step it with the leader's actions until an end.

    `operator`/`virtual` drive a virtual GELLO; `fps` paces the loop in real time (hardware), None runs free.
    """
    obs, info = env.reset(seed=seed)
    follower = np.asarray(obs["agent_pos"], dtype=np.float64)
    if virtual is not None:
        operator.reset()
        virtual.hold(follower, settle=True)  # the operator first matches the follower's pose, as a person would
    ramp = start_leader(teleop, follower)
    frames: list[tuple[dict, np.ndarray]] = []
    for _ in range(max_steps):
        tick = time.perf_counter()
        command = controls.poll(recording=True)
        if command in ("save", "rerecord", "discard", "quit"):
            return Episode(frames, command, bool(info.get("is_success", False)))
        if virtual is not None:
            virtual.hold(operator(obs))
        action = leader_vector(teleop.get_action())
        if ramp is not None:
            action = ramp(action)
        frames.append((copy.deepcopy(obs), action.astype(np.float32)))  # envs may reuse their buffers
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
        if fps is not None:
            time.sleep(max(0.0, 1.0 / fps - (time.perf_counter() - tick)))
    return Episode(frames, "save", bool(info.get("is_success", False)))


def store_episode(writer: DemoWriter, episode: Episode, info: dict, task: str, keep_failed: bool) -> bool:
    """Save an episode that ended with `save` (and succeeded, unless `keep_failed`); discard any other.

    Ctrl-C during the save is deferred until it is done. Returns whether the episode was saved.
    """
    keep = episode.outcome == "save" and (episode.success or keep_failed)
    if keep and len(episode.frames) < 2:
        print(f"Not saving a {len(episode.frames)}-frame episode (at least 2 frames are needed).", flush=True)
        keep = False
    if not keep:
        writer.discard_episode(info)
        print(f"Dropped the episode ({episode.outcome}, success={episode.success}).", flush=True)
        return False
    with sigint_deferred():
        for obs, action in episode.frames:
            writer.add_frame(obs, action, task)
        writer.save_episode(info)
    print(f"Saved episode {writer.num_episodes - 1} with {len(episode.frames)} frames.", flush=True)
    return True


def make_leader(cfg: RecordConfig, env, calibration_dir) -> tuple:
    """Connect the leader: `(teleop, None, None)` for `cfg.teleop`, else a calibrated virtual GELLO
    `(virtual.teleop, operator, virtual)` whose calibration goes to the temporary `calibration_dir`."""
    if cfg.teleop is not None:
        from lerobot.teleoperators.utils import make_teleoperator_from_config

        teleop = make_teleoperator_from_config(cfg.teleop)
        teleop.connect()
        return teleop, None, None
    virtual = VirtualGello(cfg.virtual, Path(calibration_dir.name))
    virtual.connect_and_calibrate()
    operator = (
        ScriptedOperator(env, np.random.default_rng(cfg.seed))
        if cfg.source == "scripted"
        else ReplayOperator(np.load(cfg.source))
    )
    return virtual.teleop, operator, virtual


def record(cfg: RecordConfig, controls: Controls | None = None) -> int:
    """Record until `cfg.num_episodes` episodes are saved or the operator quits; returns how many were saved."""
    import gym_bimanual  # noqa: F401  (registers the tasks)
    import gymnasium as gym

    from lerobot_hemidiff.perception import dino

    modalities = cfg.modalities or ()
    dino.check_dataset_source(cfg.root, modalities)
    env = gym.make(
        cfg.env_id,
        **({"modalities": dino.env_modalities(cfg.modalities)} if cfg.modalities is not None else {}),
        cameras=tuple(cfg.cameras),
        image_size=tuple(cfg.image_size),
        num_points=cfg.num_points,
        difficulty=cfg.difficulty,
    )
    max_steps = cfg.max_steps or env.spec.max_episode_steps
    task = cfg.task or env.unwrapped.task_description
    env = dino.wrap(env, modalities, cfg.dino_weights, cfg.root, cfg.dino_channels, cfg.dino_allow_download)
    writer = DemoWriter(cfg.root, cfg.repo_id, env)  # rolls back a save that a previous run did not finish
    attempt = len(writer.saved_info) + len(writer.discarded_info)
    if "dino" in modalities and env.projection is None:
        fit_seeds = range(cfg.seed + attempt, cfg.seed + attempt + dino.FIT_SEEDS)
        writer.add_file(dino.PROJECTION_FILE, env.fit_projection(fit_seeds).save)
    calibration_dir = tempfile.TemporaryDirectory(prefix="virtual_gello_") if cfg.teleop is None else None
    teleop, operator, virtual = make_leader(cfg, env, calibration_dir)  # may prompt: before the terminal goes raw
    if controls is None:
        controls = KeyboardControls() if cfg.controls == "keyboard" else AutoControls()
    fps = None if virtual is not None else env.unwrapped.control_hz

    saved = 0
    try:
        while saved < cfg.num_episodes:
            command = controls.poll(recording=False)
            if command == "quit":
                break
            if command != "start":
                continue
            while True:  # re-record loops back here
                seed = cfg.seed + attempt
                attempt += 1
                print(f"Recording episode {writer.num_episodes} (seed {seed})...", flush=True)
                try:
                    episode = run_episode(env, teleop, controls, seed, max_steps, operator, virtual, fps)
                except LeaderFollowerMismatchError as error:
                    if cfg.controls == "auto":
                        raise
                    print(f"{error}\nPress s to try again.", flush=True)
                    episode = None
                    break
                info = {"seed": seed, "success": episode.success, "source": "virtual_gello" if virtual else "teleop"}
                if episode.outcome != "rerecord":
                    break
                writer.discard_episode(info)
                print("Re-recording.", flush=True)
            if episode is None:
                continue
            saved += store_episode(writer, episode, info, task, keep_failed=cfg.controls != "auto" or cfg.save_failed)
            if episode.outcome == "quit":
                break
    finally:
        writer.finalize()
        if teleop.is_connected:
            teleop.disconnect()
        if isinstance(controls, KeyboardControls):
            controls.close()
        if calibration_dir is not None:
            calibration_dir.cleanup()
        env.close()
    if "dino" in modalities:
        print(env.cost(), flush=True)
    return saved
