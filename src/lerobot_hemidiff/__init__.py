"""HemiDiff: compositional multimodal diffusion policy for bimanual manipulation (LeRobot plugin).

Importing this package registers with LeRobot's CLIs the policy `hemidiff`, the env `bimanual` (gym_bimanual) and
the teleoperators `gello` / `bi_gello`, and installs the fast LeRobotDataset reader (`dataset_reader`; off with
`HEMIDIFF_FAST_DATASET=0`), and shortens LeRobot's torchcodec-fallback warning to one line (`torchcodec_notice`).
"""

from . import torchcodec_notice

torchcodec_notice.install()  # before anything below builds a LeRobot dataset or config

from . import dataset_reader, env_config, teleop  # noqa: F401  (registrations)
from .configuration_hemidiff import ExpertSpec, HemiDiffConfig

dataset_reader.install()

__all__ = ["ExpertSpec", "HemiDiffConfig"]
