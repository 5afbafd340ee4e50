"""Scripted experts for the gym_bimanual tasks (mink differential IK on the TCP sites, phases gated on
convergence or contact). ``make_expert(env, rng)`` returns an object with ``reset()`` and
``__call__(obs) -> action (14,)``; it uses only the env's public API."""

from __future__ import annotations

import numpy as np

from gym_bimanual.scripted.core import PhaseExpert, Rollout, rollout
from gym_bimanual.scripted.handover import handover_phases
from gym_bimanual.scripted.lift_tray import lift_tray_phases
from gym_bimanual.scripted.occluded_retrieve import occluded_retrieve_phases
from gym_bimanual.scripted.peg_in_hole import peg_in_hole_phases
from gym_bimanual.tasks.handover import HandoverEnv
from gym_bimanual.tasks.lift_tray import LiftTrayEnv
from gym_bimanual.tasks.occluded_retrieve import OccludedRetrieveEnv
from gym_bimanual.tasks.peg_in_hole import PegInHoleEnv

__all__ = ["EXPERT_PHASES", "PhaseExpert", "Rollout", "make_expert", "rollout"]

EXPERT_PHASES = {
    LiftTrayEnv: lift_tray_phases,
    HandoverEnv: handover_phases,
    PegInHoleEnv: peg_in_hole_phases,
    OccludedRetrieveEnv: occluded_retrieve_phases,
}
"""Task env class -> function ``(rng) -> list[Phase]`` building one demonstration's phases."""


def make_expert(env, rng: np.random.Generator | None = None) -> PhaseExpert:
    """Scripted expert for a (possibly wrapped) gym_bimanual env; ``rng`` randomises the demonstrations."""
    task = env.unwrapped
    rng = np.random.default_rng() if rng is None else rng
    for cls, phases in EXPERT_PHASES.items():
        if isinstance(task, cls):
            return PhaseExpert(task, rng, lambda build=phases: build(rng))
    raise ValueError(f"no scripted expert for {type(task).__name__}; known: {[c.__name__ for c in EXPERT_PHASES]}")
