"""hemidiff-aloha-demos writes a video LeRobotDataset laid out as the hub's ALOHA sim datasets: its frames read back
through LeRobotDataset are the rendered ones (up to video loss), it appends on a second run, skips failed episodes
unless asked, and refuses a root it cannot append to."""

import json
import shutil

import numpy as np
import pytest
from gym_aloha.constants import JOINTS
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_hemidiff.aloha import scripted, tasks
from lerobot_hemidiff.cli.aloha_demos import main

TASK = "AlohaTransferCube-v0"
SIZE = (240, 320)
STEPS = 30
REPO = "local/aloha_test"


def record(root, episodes, *extra):
    return main(["--task", TASK, "--num-episodes", str(episodes), "--root", str(root), "--repo-id", REPO,
                 "--image-size", *map(str, SIZE), "--max-steps", str(STEPS), *extra])


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    """Two short (failed, kept) episodes, seeds 0 and 1."""
    root = tmp_path_factory.mktemp("aloha") / "ds"
    assert record(root, 2, "--keep-failures") == 0
    return root


def test_the_dataset_has_the_hub_layout_and_video_files(root):
    info = json.loads((root / "meta" / "info.json").read_text())
    assert info["fps"] == 50 and info["robot_type"] == "aloha"
    assert info["total_episodes"] == 2 and info["total_frames"] == 2 * STEPS
    image = info["features"]["observation.images.top"]
    assert image["dtype"] == "video" and image["shape"] == [*SIZE, 3] and image["info"]["video.fps"] == 50
    for key in ("observation.state", "action"):
        assert info["features"][key]["dtype"] == "float32" and info["features"][key]["shape"] == [14]
        assert info["features"][key]["names"] == list(JOINTS)
    assert sorted(p.suffix for p in (root / "videos" / "observation.images.top").rglob("*.*")) == [".mp4"]
    assert not (root / "images").exists() and not list(root.rglob("*.png"))  # encoded, not left as PNG
    assert json.loads((root / "meta" / "aloha_demos.json").read_text()) == {"task": TASK, "saved": [0, 1],
                                                                            "discarded": []}


def test_frames_read_back_are_the_rendered_observations(root):
    ds = LeRobotDataset(REPO, root=root)
    env = tasks.make_env(TASK)
    expert = scripted.make_expert(TASK, env, np.random.default_rng(1))
    replay = list(scripted.episode(env, expert, 1, max_steps=STEPS, image_size=SIZE))
    first = int(ds.meta.episodes["dataset_from_index"][1])
    assert ds[first]["task"] == tasks.get_task(TASK).description

    def error(k: int, step: int) -> float:
        image = ds[first + k]["observation.images.top"].permute(1, 2, 0).numpy() * 255  # float CHW in [0, 1]
        return float(np.abs(image - replay[step].obs["pixels"]["top"]).mean())

    for k in (0, STEPS // 2, STEPS - 1):
        item = ds[first + k]
        assert int(item["episode_index"]) == 1 and int(item["frame_index"]) == k
        np.testing.assert_array_equal(item["action"].numpy(), replay[k].action)
        np.testing.assert_allclose(item["observation.state"].numpy(), replay[k].obs["agent_pos"], atol=1e-6)
        assert error(k, k) < 1.5, k  # of 255: video is lossy
    for k in (10, 20):  # the arm moves: each frame is nearer its own step's rendering than a step before or after
        assert error(k, k) < min(error(k, k - 1), error(k, k + 1)), k


def test_a_second_run_appends_the_next_seeds(root, tmp_path):
    copy = tmp_path / "ds"
    shutil.copytree(root, copy)
    assert record(copy, 3, "--keep-failures") == 0
    assert LeRobotDataset(REPO, root=copy).num_episodes == 3
    assert json.loads((copy / "meta" / "aloha_demos.json").read_text())["saved"] == [0, 1, 2]


def test_failed_episodes_are_skipped_unless_kept(tmp_path, capsys):
    assert record(tmp_path / "ds", 1, "--max-attempts", "2") == 1
    summary = json.loads(capsys.readouterr().out.splitlines()[0])
    assert summary["episodes_in_dataset"] == 0 and summary["failed_this_run"] == 2
    assert json.loads((tmp_path / "ds" / "meta" / "aloha_demos.json").read_text())["discarded"] == [0, 1]


def test_a_root_with_other_features_is_refused_in_one_line(root, capsys):
    assert main(["--task", TASK, "--num-episodes", "3", "--root", str(root), "--repo-id", REPO,
                 "--image-size", "48", "64"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"hemidiff-aloha-demos: {root} holds a dataset with features") and err.count("\n") == 1
    assert "use another --root or the same --image-size" in err
