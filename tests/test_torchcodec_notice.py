"""Without loadable torchcodec (no FFmpeg libraries), the project's CLIs start without a traceback: LeRobot's
fallback warning becomes one line saying PyAV is used; other log records pass untouched."""

import logging
import os
import shutil
import subprocess
import sys

import bounded

from lerobot_hemidiff.torchcodec_notice import LOGGER, NOTICE, TorchcodecFallbackFilter

PICK_BACKEND_TWICE = (
    "from lerobot.utils.import_utils import get_safe_default_video_backend as pick\n"
    "print(pick(), pick())\n"
)
ENV = {**os.environ, "MUJOCO_GL": "egl", "HF_HUB_OFFLINE": "1"}


def run_python(code: str) -> subprocess.CompletedProcess:
    return bounded.run([sys.executable, "-c", code], env=ENV, timeout=120, check=True)


def test_hemidiff_demos_help_prints_no_traceback():
    exe = shutil.which("hemidiff-demos", path=os.path.dirname(sys.executable)) or "hemidiff-demos"
    result = bounded.run([exe, "--help"], env=ENV, timeout=120, check=True)
    assert "Traceback" not in result.stderr and "--task" in result.stdout


def test_the_video_backend_choice_logs_at_most_one_line_after_the_plugin_import():
    bare = run_python(PICK_BACKEND_TWICE)
    plugin = run_python("import lerobot_hemidiff\n" + PICK_BACKEND_TWICE)
    assert bare.stdout == plugin.stdout  # the same backend is chosen
    assert "Traceback" not in plugin.stderr
    lines = [line for line in plugin.stderr.splitlines() if line.strip()]
    if bare.stdout.split() == ["pyav", "pyav"] and "cannot be loaded" in bare.stderr:
        assert "Traceback" in bare.stderr  # LeRobot's own warning carries torchcodec's traceback, twice
        assert lines == [f"WARNING:{LOGGER}:{NOTICE}"]
    else:  # torchcodec loads (or is absent): nothing to shorten
        assert len(lines) <= 1


def test_the_filter_rewrites_only_the_torchcodec_warning_and_only_once():
    records = []
    handler = logging.Handler()
    handler.emit = records.append
    logger = logging.getLogger("test_torchcodec_notice")
    logger.addFilter(TorchcodecFallbackFilter())
    logger.addHandler(handler)
    logger.propagate = False
    try:
        logger.warning("Could not load libtorchcodec.\nTraceback (most recent call last): ...\n"
                       "'torchcodec' is installed but cannot be loaded (see the error above). Falling back to 'pyav'.")
        logger.warning("%s is installed but cannot be loaded", "'torchcodec'")  # a repeat: dropped
        logger.error("a real error: %s", "disk full")
        logger.warning("'torchcodec' is not available in your platform")
    finally:
        logger.removeHandler(handler)
    assert [r.getMessage() for r in records] == [
        NOTICE,
        "a real error: disk full",
        "'torchcodec' is not available in your platform",
    ]
    assert [r.levelno for r in records] == [logging.WARNING, logging.ERROR, logging.WARNING]


def test_importing_the_plugin_installs_the_filter_once():
    import lerobot_policy_hemidiff  # noqa: F401
    from lerobot_hemidiff import torchcodec_notice

    torchcodec_notice.install()
    filters = logging.getLogger(LOGGER).filters
    assert sum(isinstance(f, TorchcodecFallbackFilter) for f in filters) == 1
