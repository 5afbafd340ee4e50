"""Processor: the four standard step names, guarded statistics, per-channel point-cloud normalisation."""

import pytest
import torch
from helpers import tiny_config

from lerobot_hemidiff.normalization import guard_stats
from lerobot_hemidiff.processor_hemidiff import make_hemidiff_pre_post_processors


def stats():
    return {
        "observation.state": {"min": torch.zeros(14), "max": torch.cat([torch.full((13,), 2.0), torch.tensor([1e-4])])},
        "observation.pointcloud": {"min": torch.tensor([-1.0, -1, 0, 0, 0, 0]), "max": torch.tensor([1.0, 1, 1, 1, 1, 1])},
        "observation.tactile": {"min": torch.zeros(4), "max": torch.full((4,), 2.0)},
        "observation.images.cam0": {"mean": torch.full((3, 1, 1), 0.5), "std": torch.full((3, 1, 1), 1e-6)},
        "action": {"min": torch.arange(14.0), "max": torch.arange(14.0) * 3 + 1},
    }


def test_guard_widens_narrow_ranges_and_small_std():
    guarded = guard_stats(stats(), min_range=0.1, min_std=1e-3)
    state = guarded["observation.state"]
    assert torch.allclose(state["max"][13] - state["min"][13], torch.tensor(0.1))
    assert torch.allclose((state["max"][13] + state["min"][13]) / 2, torch.tensor(5e-5))
    assert torch.equal(state["max"][:13], torch.full((13,), 2.0))
    assert torch.all(guarded["observation.images.cam0"]["std"] >= 1e-3)


def test_pipelines_keep_lerobot_step_names_and_normalise_per_channel():
    config = tiny_config()
    pre, post = make_hemidiff_pre_post_processors(config, stats())
    names = {type(s).__name__ for s in pre.steps} | {type(s).__name__ for s in post.steps}
    assert {"RenameObservationsProcessorStep", "DeviceProcessorStep", "NormalizerProcessorStep",
            "UnnormalizerProcessorStep"} <= names
    points = torch.tensor([[[1.0, -1.0, 0.5, 0.0, 1.0, 0.5]] * 32])
    out = pre({"observation.state": torch.full((1, 14), 1.0), "observation.pointcloud": points,
               "observation.tactile": torch.ones(1, 16, 16, 4),
               "observation.images.cam0": torch.full((1, 3, 64, 64), 0.5)})
    assert torch.allclose(out["observation.pointcloud"][0, 0], torch.tensor([1.0, -1.0, 0.0, -1.0, 1.0, 0.0]))
    assert torch.allclose(out["observation.tactile"], torch.zeros(1, 16, 16, 4))
    assert_state_uses_the_floored_range(out["observation.state"])
    # Actions: [-1, 1] maps back onto each dimension's own [min, max]; the round trip is the identity.
    action_stats = stats()["action"]
    assert torch.allclose(post(-torch.ones(1, 14)), action_stats["min"][None])
    assert torch.allclose(post(torch.ones(1, 14)), action_stats["max"][None])
    actions = action_stats["min"] + torch.rand(5, 14) * (action_stats["max"] - action_stats["min"])
    normalised = pre({"observation.state": torch.zeros(5, 14), "action": actions})["action"]
    assert not torch.allclose(normalised, actions)
    assert torch.allclose(post(normalised), actions, atol=1e-5)


def assert_state_uses_the_floored_range(state):
    """State 1.0 everywhere: range [0, 2] gives 0 and the nearly constant dimension 13 (range 1e-4 around 5e-5) is
    normalised with the 0.1 floor, [5e-5 - 0.05, 5e-5 + 0.05], to 2 * (1 - (5e-5 - 0.05)) / 0.1 - 1 = 19.999."""
    assert torch.allclose(state[0, :13], torch.zeros(13), atol=1e-6)
    assert state[0, 13].item() == pytest.approx(19.999, abs=1e-3)


def test_lerobot_factory_builds_these_pipelines_so_the_floors_apply_under_lerobot_train():
    from lerobot.policies.factory import make_pre_post_processors

    pre, _ = make_pre_post_processors(tiny_config(), dataset_stats=stats())
    assert_state_uses_the_floored_range(pre({"observation.state": torch.full((1, 14), 1.0)})["observation.state"])
