"""HemiDiff: compositional multimodal diffusion policy for bimanual manipulation (LeRobot plugin).

Importing this package registers with LeRobot's CLIs the policy `hemidiff`, the env `bimanual` (gym_bimanual) and
the teleoperators `gello` / `bi_gello`.
"""

from . import env_config, teleop  # noqa: F401  (registrations)
from .configuration_hemidiff import ExpertSpec, HemiDiffConfig

__all__ = ["ExpertSpec", "HemiDiffConfig"]
