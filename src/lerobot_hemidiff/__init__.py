"""HemiDiff: compositional multimodal diffusion policy for bimanual manipulation (LeRobot plugin).

Importing this package registers the `hemidiff` policy type with LeRobot's CLIs.
"""

from .configuration_hemidiff import ExpertSpec, HemiDiffConfig

__all__ = ["ExpertSpec", "HemiDiffConfig"]
