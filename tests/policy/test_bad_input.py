"""Bad input is an error naming what is wrong and what is allowed: requested modalities, expert keys and names the
dataset lacks, out-of-range field values, observations that cannot feed a trained policy."""

import logging

import pytest
import torch
from helpers import input_features, random_batch, tiny_config

from lerobot_hemidiff.configuration_hemidiff import ExpertSpec
from lerobot_hemidiff.modeling_hemidiff import HemiDiffPolicy

STATE_AND_TACTILE = input_features(images=0, pointcloud=False, tactile=True)
STATE_ONLY = input_features(images=0, pointcloud=False, tactile=False)
HAS = r"the dataset has modalities \['tactile', 'state'\]"


def test_a_requested_modality_the_dataset_lacks_is_an_error_listing_what_it_has():
    with pytest.raises(ValueError, match=rf"`modalities` requests \['pointcloud'\], which the dataset lacks: {HAS}"):
        HemiDiffPolicy(tiny_config(input_features=STATE_AND_TACTILE, modalities=["pointcloud"]))
    with pytest.raises(ValueError, match=r"requests \['rgb'\]"):
        HemiDiffPolicy(tiny_config(input_features=STATE_AND_TACTILE, modalities=["tactile", "rgb"]))


def test_an_expert_key_train_expert_or_disabled_modality_the_dataset_lacks_lists_what_it_has():
    depth = ExpertSpec(name="d", modality="pointcloud", input_keys=["observation.depth"])
    with pytest.raises(ValueError, match=rf"missing observation key 'observation.depth'; {HAS}"):
        HemiDiffPolicy(tiny_config(input_features=STATE_AND_TACTILE, experts=[depth]))
    with pytest.raises(ValueError, match=rf"`train_experts` names unknown experts \['pointcloud'\].*{HAS}"):
        HemiDiffPolicy(tiny_config(input_features=STATE_AND_TACTILE, train_experts=["pointcloud"]))
    with pytest.raises(ValueError, match=rf"`disabled_modalities` names unknown experts \['rgb'\].*{HAS}"):
        HemiDiffPolicy(tiny_config(input_features=STATE_AND_TACTILE, disabled_modalities=["rgb"]))


def test_the_state_expert_fallback_only_without_a_request_and_sensors_and_it_is_logged(caplog):
    with caplog.at_level(logging.WARNING, logger="lerobot_hemidiff"):
        config = tiny_config(input_features=STATE_ONLY)
        HemiDiffPolicy(config)
    assert [s.name for s in config.experts] == ["state"]
    assert "no sensor modality" in caplog.text
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="lerobot_hemidiff"):
        sensors = tiny_config(input_features=STATE_AND_TACTILE)
        HemiDiffPolicy(sensors)
        explicit = tiny_config(input_features=STATE_ONLY, modalities=["state"])
        HemiDiffPolicy(explicit)
    assert [s.name for s in sensors.experts] == ["tactile"]
    assert [s.name for s in explicit.experts] == ["state"]
    assert "no sensor modality" not in caplog.text


@pytest.mark.parametrize(
    ("field", "value", "allowed"),
    [
        ("router_mode", "fixd", r"one of \('asymmetric', 'global', 'uniform', 'fixed'\)"),
        ("coordination_mode", "space", r"one of \('time', 'proprio'\)"),
        ("n_obs_steps", 0, "an integer >= 1"),
        ("num_inference_steps", 50, r"null or an integer in \[1, num_train_timesteps=10\]"),
        ("router_modality_dropout", 1.0, r"in \[0, 1\)"),
        ("coordination_window", 4, "a positive odd integer"),
        ("coordination_lambda", -1.0, r">= 0 \(0 = unguided\)"),
    ],
)
def test_a_bad_field_value_names_the_field_the_value_and_the_allowed_values(field, value, allowed, caplog):
    message = rf"`{field}` must be {allowed}, got {value!r}"
    with caplog.at_level(logging.ERROR, logger="lerobot_hemidiff"), pytest.raises(ValueError, match=message):
        tiny_config(**{field: value})
    assert f"`{field}` must be" in caplog.text  # logged too: draccus replaces the exception's message


# ---------------------------------------------------------------- observations at evaluation time
@pytest.fixture(scope="module")
def policy():
    torch.manual_seed(0)
    return HemiDiffPolicy(tiny_config(input_features=input_features(images=1, pointcloud=True, tactile=False))).eval()


def observation(policy, **replace):
    """One env step's batched observation (B=1), as lerobot-eval hands it over, with keys replaced or removed."""
    obs = {k: v[:, -1] for k, v in random_batch(policy.config, batch_size=1, with_action=False).items()}
    for key, value in replace.items():
        key = key.replace("__", ".")
        if value is None:
            del obs[key]
        else:
            obs[key] = value
    return obs


def test_a_point_count_image_size_or_state_size_that_differs_from_training_names_key_and_both_shapes(policy):
    cases = [
        ("observation.pointcloud", torch.randn(1, 16, 6), r"\(32, 6\).*\(16, 6\)"),
        ("observation.images.cam0", torch.rand(1, 3, 48, 64), r"\(3, 64, 64\).*\(3, 48, 64\)"),
        ("observation.state", torch.zeros(1, 12), r"\(14,\).*\(12,\)"),
    ]
    for key, value, shapes in cases:
        policy.reset()
        obs = observation(policy)
        obs[key] = value
        with pytest.raises(ValueError, match=rf"observation key '{key}': the policy was trained on shape {shapes}"):
            policy.select_action(obs)


def test_an_integer_observation_is_refused_naming_key_and_dtype(policy):
    policy.reset()
    obs = observation(policy)
    obs["observation.pointcloud"] = torch.zeros(1, 32, 6, dtype=torch.int64)
    with pytest.raises(ValueError, match=r"observation key 'observation.pointcloud'.*floating point.*torch.int64"):
        policy.select_action(obs)


def test_a_key_every_expert_needs_is_an_error_one_some_need_is_masked_and_logged_once(caplog):
    only_points = HemiDiffPolicy(tiny_config(
        input_features=input_features(images=0, pointcloud=True, tactile=False), modalities=["pointcloud"])).eval()
    obs = observation(only_points)
    del obs["observation.pointcloud"]
    with pytest.raises(ValueError, match=r"missing observation key\(s\) \['observation.pointcloud'\] that every "
                                         r"expert needs.*the env gives \['observation.state'\]"):
        only_points.select_action(obs)

    two = HemiDiffPolicy(tiny_config(input_features=input_features(images=0, pointcloud=True, tactile=True))).eval()
    with caplog.at_level(logging.WARNING, logger="lerobot_hemidiff"):
        for _ in range(2 * two.config.n_action_steps):
            obs = observation(two)
            del obs["observation.tactile"]
            assert torch.isfinite(two.select_action(obs)).all()
    assert caplog.text.count("expert 'tactile' masked") == 1


def test_a_bad_expert_spec_value_names_the_expert_the_field_and_the_allowed_values():
    with pytest.raises(ValueError, match=r"Expert 'rgb': `vision_backbone` must be one of \('resnet18', .*got 'resnet19'"):
        tiny_config(experts=[ExpertSpec(name="rgb", modality="rgb", vision_backbone="resnet19")])
    with pytest.raises(ValueError, match=r"Expert 'tac': `feature_dim` must be an integer >= 1, got 0"):
        tiny_config(experts=[ExpertSpec(name="tac", modality="tactile", feature_dim=0)])


def test_coordination_without_min_max_actions_names_the_setting_to_change(caplog):
    import draccus
    from lerobot.configs import NormalizationMode

    from lerobot_hemidiff.configuration_hemidiff import HemiDiffConfig

    def mapping(**modes):
        base = {"VISUAL": "MEAN_STD", "STATE": "MIN_MAX", "ENV": "MIN_MAX", "ACTION": "MIN_MAX", **modes}
        return {k: NormalizationMode(v) for k, v in base.items()}

    with pytest.raises(ValueError, match=r"needs ACTION normalised MIN_MAX, .*gives MEAN_STD: set --policy.normaliz"):
        tiny_config(normalization_mapping=mapping(ACTION="MEAN_STD"))
    with pytest.raises(ValueError, match=r"needs STATE normalised MIN_MAX"):  # proprio mode matches the min-max state
        tiny_config(normalization_mapping=mapping(STATE="MEAN_STD"), coordination_mode="proprio")
    tiny_config(normalization_mapping=mapping(ACTION="MEAN_STD"), coordination_lambda=0.0)  # unguided: any
    tiny_config(normalization_mapping=mapping(STATE="MEAN_STD"), coordination_mode="time")
    with caplog.at_level(logging.ERROR), pytest.raises(draccus.utils.ParsingError):  # CLI: logged, then draccus'
        draccus.parse(
            HemiDiffConfig,
            args=['--normalization_mapping={"VISUAL": "MEAN_STD", "STATE": "MIN_MAX", "ACTION": "IDENTITY"}'],
        )
    assert "needs ACTION normalised MIN_MAX, but `normalization_mapping` gives IDENTITY" in caplog.text


def test_bf16_autocast_on_a_cpu_without_native_bf16_is_an_error_and_allowed_where_it_is_native(monkeypatch):
    import lerobot_hemidiff.modeling_hemidiff as modeling

    monkeypatch.setattr(modeling, "native_cpu_bf16", lambda: False)
    with pytest.raises(ValueError, match=r"--policy.use_amp=true .* no native bf16 .* set --policy.use_amp=false"):
        HemiDiffPolicy(tiny_config(input_features=STATE_AND_TACTILE, use_amp=True))
    HemiDiffPolicy(tiny_config(input_features=STATE_AND_TACTILE, use_amp=False))
    monkeypatch.setattr(modeling, "native_cpu_bf16", lambda: True)
    assert HemiDiffPolicy(tiny_config(input_features=STATE_AND_TACTILE, use_amp=True)).config.use_amp
