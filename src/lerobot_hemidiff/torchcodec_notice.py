"""One line instead of torchcodec's traceback when it cannot load.

LeRobot picks its video decoder with ``lerobot.utils.import_utils.get_safe_default_video_backend``: when torchcodec is
installed but its libraries do not load (no FFmpeg shared libraries), it logs a warning whose text is torchcodec's
error, the traceback of every FFmpeg version it tried (~60 lines), once per dataset or config built. The filter
below, on that logger only, turns exactly that warning into one line, once per process; every other record passes
untouched. ``python -c "import torchcodec"`` shows the full error.
"""

from __future__ import annotations

import logging

LOGGER = "lerobot.utils.import_utils"
"""The logger LeRobot's warning comes from."""
MARKER = "'torchcodec' is installed but cannot be loaded"
"""Text of LeRobot's warning (after torchcodec's error)."""
NOTICE = (
    "torchcodec cannot load (FFmpeg's shared libraries are missing or unsupported): videos are decoded with PyAV "
    "(details: python -c 'import torchcodec')"
)


class TorchcodecFallbackFilter(logging.Filter):
    """Rewrites LeRobot's torchcodec-fallback warning to ``NOTICE`` the first time, drops its repeats."""

    def __init__(self):
        super().__init__()
        self.reported = False

    def filter(self, record: logging.LogRecord) -> bool:
        if MARKER not in record.getMessage():
            return True
        if self.reported:
            return False
        self.reported = True
        record.msg, record.args, record.exc_info = NOTICE, (), None
        return True


def install() -> None:
    """Add the filter to LeRobot's import-utils logger (once)."""
    logger = logging.getLogger(LOGGER)
    if not any(isinstance(f, TorchcodecFallbackFilter) for f in logger.filters):
        logger.addFilter(TorchcodecFallbackFilter())
