"""LeRobot 0.6.1's policy contract, as its own tests/policies/test_policies.py states it for every policy: factory
lookups by name, the `config` annotation LeRobot reads, construction from the defaults and a dataset's features, an
exact save/load round trip; plus the error a single-arm dataset gets (HemiDiff needs two arms)."""

import inspect

import pytest
import torch
from lerobot.configs.types import FeatureType
from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata
from lerobot.policies.factory import get_policy_class, make_policy, make_policy_config, make_pre_post_processors
from lerobot.utils.feature_utils import dataset_to_policy_features

from lerobot_hemidiff import HemiDiffConfig
from lerobot_hemidiff.modeling_hemidiff import HemiDiffPolicy
from lerobot_hemidiff.processor_hemidiff import make_hemidiff_pre_post_processors


def dataset_features(action_dim: int) -> dict:
    """LeRobot's `dummy_dataset_metadata` features: one 84x84 camera, state and action of `action_dim`."""
    return {
        "observation.images.laptop": {"dtype": "image", "shape": (84, 84, 3), "names": ["height", "width", "channels"]},
        "action": {"dtype": "float32", "shape": (action_dim,), "names": None},
        "observation.state": {"dtype": "float32", "shape": (action_dim,), "names": None},
    }


def default_config(action_dim: int) -> HemiDiffConfig:
    """`make_policy_config("hemidiff")` with the features set as LeRobot's test_policy_defaults sets them."""
    config = make_policy_config("hemidiff", device="cpu", push_to_hub=False)
    features = dataset_to_policy_features(dataset_features(action_dim))
    config.output_features = {k: ft for k, ft in features.items() if ft.type is FeatureType.ACTION}
    config.input_features = {k: ft for k, ft in features.items() if k not in config.output_features}
    return config


@pytest.fixture(scope="module")
def default_policy():
    torch.manual_seed(0)
    return get_policy_class("hemidiff")(default_config(action_dim=14))


def test_the_factory_finds_the_policy_and_config_by_name():
    policy_cls = get_policy_class("hemidiff")
    assert policy_cls is HemiDiffPolicy and policy_cls.name == "hemidiff"
    assert policy_cls.config_class is HemiDiffConfig
    assert type(make_policy_config("hemidiff")) is HemiDiffConfig


def test_the_config_annotation_lerobot_reads_is_the_config_class():
    annotation = inspect.signature(HemiDiffPolicy.__init__).parameters["config"].annotation
    assert inspect.isclass(annotation), f"the `config` annotation is {annotation!r}, not a class"
    assert issubclass(HemiDiffConfig, annotation)


def test_the_defaults_build_a_policy_and_processors(default_policy):
    assert isinstance(default_policy, HemiDiffPolicy)
    config = default_policy.config
    assert [s.name for s in config.experts] == ["rgb"]
    pre, post = make_pre_post_processors(config)  # resolved by LeRobot's naming convention
    own_pre, own_post = make_hemidiff_pre_post_processors(config)
    assert [type(s) for s in pre.steps] == [type(s) for s in own_pre.steps]
    assert [type(s) for s in post.steps] == [type(s) for s in own_post.steps]


def test_save_and_load_give_equal_config_and_exactly_equal_tensors(default_policy, tmp_path):
    default_policy.save_pretrained(tmp_path)
    loaded = HemiDiffPolicy.from_pretrained(tmp_path)
    assert loaded.config == default_policy.config
    saved, restored = default_policy.state_dict(), loaded.state_dict()
    assert saved.keys() == restored.keys()
    assert {n for n, _ in default_policy.named_buffers()} & set(saved)  # the buffers are compared too
    unequal = [k for k in saved if not torch.equal(saved[k], restored[k])]
    assert not unequal, unequal


@pytest.mark.parametrize("route", ["policy_class", "make_policy"])
def test_a_single_arm_dataset_is_refused_naming_the_flags_to_set(route, tmp_path):
    if route == "policy_class":
        with pytest.raises(ValueError) as info:
            HemiDiffPolicy(default_config(action_dim=6))
    else:
        meta = LeRobotDatasetMetadata.create(repo_id="local/single_arm", fps=10, features=dataset_features(6),
                                             root=tmp_path / "single_arm", use_videos=False)
        with pytest.raises(ValueError) as info:
            make_policy(make_policy_config("hemidiff", device="cpu"), ds_meta=meta)
    message = str(info.value)
    assert "--policy.left_arm_dims" in message and "--policy.right_arm_dims" in message, message
    assert "6 action dimensions" in message, message
