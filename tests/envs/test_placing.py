"""Place-on-target tasks (Handover, OccludedRetrieve): stages, success, hold_steps and the staged reward.

States are crafted by setting the object's free joint (and the task's stage-3 latch, ``_handed_over`` /
``_retrieved``) and then read through ``_evaluate`` or ``step``; the two states a crafted pose cannot give (a
mid-air handover, the left fingers on the bar) come from the scripted Handover expert. Expected values are
written out from the task docstrings' rules, not taken from the code under test.
"""

import gym_bimanual
import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gym_bimanual import robot
from gym_bimanual.base_env import RESTING
from gym_bimanual.geometry import tilt_deg
from gym_bimanual.scripted import make_expert
from gym_bimanual.tasks.handover import BAR_HALF
from gym_bimanual.tasks.occluded_retrieve import CUBE_HALF

PLACE = {"place_on_target": True}
"""Easy's ranges and tolerance with stage 4."""
PLACING = {"Handover": ("bar", "_handed_over", BAR_HALF[2]), "OccludedRetrieve": ("cube", "_retrieved", CUBE_HALF)}
"""Task -> (placed body, stage-3 latch attribute, half height of the body in m)."""
HOLD = robot.HOME_QPOS.astype(np.float32)
"""The arms' reset pose: holding it moves nothing."""


@pytest.fixture(scope="module")
def make():
    """``make(task, difficulty)``: one state-only env per (task, difficulty) for the module, reset to seed 0."""
    envs = {}

    def get(task, difficulty):
        key = (task, repr(difficulty))
        if key not in envs:
            envs[key] = gym.make(f"gym_bimanual/{task}-v0", modalities=(), difficulty=difficulty)
        envs[key].reset(seed=0)
        return envs[key].unwrapped

    yield get
    for env in envs.values():
        env.close()


def craft(u, task, *, reached, dx=0.0, dz=0.0, tilt=0.0):
    """Put the task's object ``dx`` (m) beside the target in x, its bottom ``dz`` above the table, rolled
    ``tilt`` degrees about its x axis, at rest; set the stage-3 latch to ``reached``."""
    body, latch, half = PLACING[task]
    setattr(u, latch, reached)
    adr = u.model.joint(f"{body}/free").qposadr[0]
    vadr = u.model.joint(f"{body}/free").dofadr[0]
    target = u.target_pos()
    roll = np.deg2rad(tilt) / 2
    u.data.qpos[adr : adr + 7] = [target[0] + dx, target[1], half + dz, np.cos(roll), np.sin(roll), 0.0, 0.0]
    u.data.qvel[vadr : vadr + 6] = 0.0
    mujoco.mj_forward(u.model, u.data)


@pytest.mark.parametrize("task", list(PLACING))
def test_num_stages_is_4_with_place_on_target_else_3(make, task):
    assert make(task, "easy").num_stages == 3
    assert make(task, PLACE).num_stages == 4
    assert make(task, "hard").num_stages == 4


@pytest.mark.parametrize("task", list(PLACING))
def test_reached_object_resting_level_on_the_target_is_placed(make, task):
    u = make(task, PLACE)
    craft(u, task, reached=True)
    status = u._evaluate()
    assert (status.stage, status.success, status.progress) == (4, True, 0.0)
    assert status.extra["target_error"] == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("task", list(PLACING))
def test_placed_needs_the_stage_3_goal_reached_first(make, task):
    u = make(task, PLACE)
    craft(u, task, reached=False)
    status = u._evaluate()
    assert (status.stage, status.success) == (0, False)


@pytest.mark.parametrize("task", list(PLACING))
def test_placed_needs_the_centre_within_target_tolerance(make, task):
    u = make(task, PLACE)
    tolerance = u.difficulty.target_tolerance
    craft(u, task, reached=True, dx=tolerance - 0.005)
    assert (u._evaluate().stage, u._evaluate().success) == (4, True)
    craft(u, task, reached=True, dx=tolerance + 0.005)
    status = u._evaluate()
    assert (status.stage, status.success) == (3, False)
    assert status.extra["target_error"] == pytest.approx(tolerance + 0.005)
    assert status.progress == pytest.approx(np.exp(-5.0 * (tolerance + 0.005)))


@pytest.mark.parametrize("task", list(PLACING))
def test_placed_needs_the_object_resting_on_the_table(make, task):
    u = make(task, PLACE)
    craft(u, task, reached=True, dz=RESTING - 0.001)
    assert (u._evaluate().stage, u._evaluate().success) == (4, True)
    craft(u, task, reached=True, dz=RESTING + 0.001)
    assert (u._evaluate().stage, u._evaluate().success) == (3, False)


@pytest.mark.parametrize("task, placed_at_20_degrees", [("Handover", False), ("OccludedRetrieve", True)])
def test_only_handover_needs_the_object_tilted_under_15_degrees(make, task, placed_at_20_degrees):
    u = make(task, PLACE)
    craft(u, task, reached=True, tilt=10.0)
    assert (u._evaluate().stage, u._evaluate().success) == (4, True)
    craft(u, task, reached=True, tilt=20.0)
    assert tilt_deg(u.body_pose(PLACING[task][0])[3:]) == pytest.approx(20.0)
    status = u._evaluate()
    assert (status.stage, status.success) == ((4, True) if placed_at_20_degrees else (3, False))


@pytest.mark.parametrize("task", list(PLACING))
def test_without_place_on_target_success_is_the_goal_now_not_the_latch(make, task):
    """The goal reached earlier (latch set) but not holding now: stage 3, no success, however long it lasts."""
    u = make(task, "easy")
    craft(u, task, reached=True)
    status = u._evaluate()
    assert (status.stage, status.success) == (3, False)
    for _ in range(u.difficulty.hold_steps + 2):
        _, reward, terminated, _, info = u.step(HOLD)
        assert (info["is_success"], terminated, info["stage"]) == (False, False, 3)
        assert reward == pytest.approx((3 + 0.999) / 4)  # progress on the target is capped below the next stage


@pytest.mark.parametrize("task", list(PLACING))
def test_placed_succeeds_after_hold_steps_consecutive_steps_and_the_streak_restarts_when_left(make, task):
    u = make(task, "hard")
    hold, tolerance = u.difficulty.hold_steps, u.difficulty.target_tolerance
    assert hold == 5
    craft(u, task, reached=True)
    for _ in range(hold - 1):
        _, reward, terminated, _, info = u.step(HOLD)
        assert (info["is_success"], terminated, info["stage"], reward) == (False, False, 4, pytest.approx(0.8))
    craft(u, task, reached=True, dx=tolerance + 0.01)  # pushed off the target: the streak breaks
    _, reward, terminated, _, info = u.step(HOLD)
    assert (info["is_success"], terminated) == (False, False)
    assert info["stage"] == 4  # info's stage is the highest reached this episode
    assert info["target_error"] == pytest.approx(tolerance + 0.01, abs=1e-3)
    assert reward == pytest.approx((3 + np.exp(-5.0 * info["target_error"])) / 5)
    craft(u, task, reached=True)  # back on the target: hold_steps more steps are needed
    outcomes = [u.step(HOLD)[1:3] for _ in range(hold)]
    assert outcomes == [(pytest.approx(0.8), False)] * (hold - 1) + [(1.0, True)]


def run_expert_until(u, seed, done):
    """Step Handover ``u`` with its scripted expert from ``reset(seed)`` until ``done(info)``; per step the
    ``(action, reward, terminated, info)``."""
    expert = make_expert(u, np.random.default_rng(seed))
    expert.reset()
    obs, _ = u.reset(seed=seed)
    steps = []
    while not steps or not done(steps[-1][3]):
        assert len(steps) < gym_bimanual.TASKS["Handover"][1], "the scripted expert never reached the state"
        action = expert(obs)
        obs, reward, terminated, _, info = u.step(action)
        steps.append((action, reward, terminated, info))
    return steps


def test_handover_success_is_the_bar_held_by_the_right_arm_now(make):
    """Easy Handover: success once the right arm alone has held the bar lifted for hold_steps steps; lost (stage
    3 kept) when the right arm lets it fall."""
    u = make("Handover", "easy")
    steps = run_expert_until(u, 100, lambda info: info["is_success"])
    first = next(t for t, (*_, info) in enumerate(steps) if info["stage"] == 3)
    hold = u.difficulty.hold_steps
    assert len(steps) == first + hold
    assert [terminated for _, _, terminated, _ in steps[first:]] == [False] * (hold - 1) + [True]
    (_, before, _, info_before), (last_action, reward, _, _) = steps[-2:]
    assert reward == 1.0
    assert before == pytest.approx((3 + np.exp(-5.0 * info_before["target_error"])) / 4)
    release = last_action.copy()
    release[robot.GRIPPER_INDICES[1]] = 1.0
    for _ in range(10):
        _, reward, terminated, _, info = u.step(release)
    assert u.body_pose("bar")[2] - BAR_HALF[2] < RESTING  # dropped onto the table
    assert (info["is_success"], terminated, info["stage"], info["handed_over"]) == (False, False, 3, True)
    assert reward == pytest.approx((3 + np.exp(-5.0 * info["target_error"])) / 4)


def test_handover_bar_touched_by_the_left_arm_is_not_placed(make):
    """The left fingers closed on the bar resting on the table, the bar latched as handed over and the target
    moved under it: every placing condition but the left arm's holds, and it is not placed."""
    u = make("Handover", PLACE)
    run_expert_until(u, 100, lambda info: u._arm_grasps("left", u._bar_geoms))
    bar = u.body_pose("bar")
    u._place_target(bar[:2])
    u._handed_over = True
    mujoco.mj_forward(u.model, u.data)
    assert bar[2] - BAR_HALF[2] < RESTING and tilt_deg(bar[3:]) < 15.0 and u._arm_touches("left", u._bar_geoms)
    status = u._evaluate()
    assert status.extra["target_error"] == pytest.approx(0.0, abs=1e-9)
    assert (status.stage, status.success) == (3, False)
