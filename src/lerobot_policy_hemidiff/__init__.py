"""LeRobot plugin discovery entry point: importing it registers `hemidiff`, `bimanual` and `bi_gello`."""

import lerobot_hemidiff  # noqa: F401
