"""gym_bimanual: a bimanual MuJoCo suite (two ViperX 300 s arms, ALOHA layout) with four tasks.

Ids: ``gym_bimanual/LiftTray-v0``, ``gym_bimanual/Handover-v0``, ``gym_bimanual/PegInHole-v0``,
``gym_bimanual/OccludedRetrieve-v0``. See ``README.md`` in this package for observations, actions, difficulty
options and the scripted experts (``gym_bimanual.scripted.make_expert``).
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; must precede the first mujoco import

import gymnasium as gym

TASKS = {
    "LiftTray": ("gym_bimanual.tasks.lift_tray:LiftTrayEnv", 100),
    "Handover": ("gym_bimanual.tasks.handover:HandoverEnv", 200),
    "PegInHole": ("gym_bimanual.tasks.peg_in_hole:PegInHoleEnv", 200),
    "OccludedRetrieve": ("gym_bimanual.tasks.occluded_retrieve:OccludedRetrieveEnv", 200),
}
"""Task name -> (entry point, max_episode_steps at the default 10 Hz)."""

for _name, (_entry_point, _max_steps) in TASKS.items():
    if f"gym_bimanual/{_name}-v0" not in gym.registry:
        gym.register(id=f"gym_bimanual/{_name}-v0", entry_point=_entry_point, max_episode_steps=_max_steps)
