import atexit
import os
import shutil
import sys
import tempfile
from pathlib import Path

import torch

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("WANDB_MODE", "disabled")
# The fast reader's decoded video frames (lerobot_hemidiff.video_frames) go to a folder of this test process, not
# ~/.cache, removed when the process exits.
if "HEMIDIFF_VIDEO_FRAMES_DIR" not in os.environ:
    os.environ["HEMIDIFF_VIDEO_FRAMES_DIR"] = tempfile.mkdtemp(prefix="hemidiff_video_frames_")
    atexit.register(shutil.rmtree, os.environ["HEMIDIFF_VIDEO_FRAMES_DIR"], ignore_errors=True)
sys.path.insert(0, str(Path(__file__).parent / "policy"))
torch.set_num_threads(1)


def _declared_bound(item) -> float:
    """A test's time limit: its own `@pytest.mark.timeout(seconds)`, else the ini `timeout`."""
    mark = item.get_closest_marker("timeout")
    return float(mark.args[0]) if mark and mark.args else float(item.config.getini("timeout") or 0)


def pytest_collection_modifyitems(config, items):
    """Under pytest-xdist, start the `slow` tests first, one per worker in turn, largest declared time limit first.

    Work stealing hands each of the k workers one contiguous block of the collection (the first len // k items to the
    first worker, and so on) and steals from the blocks' ends: a long test at the end of a block would start last and
    end the run alone. Here each block begins with its share of the slow tests; the other tests keep their order.
    """
    workers = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    if workers < 2:
        return
    slow = sorted((i for i in items if i.get_closest_marker("slow")), key=_declared_bound, reverse=True)
    slow_ids = {id(i) for i in slow}
    rest = [i for i in items if id(i) not in slow_ids]
    blocks, start = [], 0
    for k in range(workers):
        size = (len(items) - start) // (workers - k)  # worksteal's split: pending // nodes remaining
        head = slow[k::workers]
        blocks.append(head + rest[:max(size - len(head), 0)])
        rest = rest[max(size - len(head), 0):]
        start += size
    items[:] = [i for block in blocks for i in block] + rest
