"""Every validation rule of HemiDiffConfig and ExpertSpec: a bad value is a ValueError naming the field and the value,
a value on the rule's boundary is accepted; and every rule the config defines has a case here."""

import re

import pytest
from helpers import tiny_config
from lerobot.configs import NormalizationMode

from lerobot_hemidiff import ExpertSpec, HemiDiffConfig
from lerobot_hemidiff.modeling_hemidiff import HemiDiffPolicy

SHORT = dict(down_dims=(16,), horizon=1, n_obs_steps=1, n_action_steps=1)
"""Overrides that allow the smallest windows (horizon 1: no U-Net downsampling)."""

# (field, bad value, boundary value that is allowed, other overrides for the boundary case)
VALUE_RULES = [
    ("router_mode", "fixd", "fixed", {}),
    ("noise_scheduler_type", "Euler", "DPMSolver", {}),
    ("prediction_type", "v_prediction", "sample", {}),
    ("coordination_mode", "space", "proprio", {}),
    ("n_obs_steps", 0, 1, {}),
    ("horizon", 0, 1, {k: v for k, v in SHORT.items() if k != "horizon"}),
    ("n_action_steps", 0, 1, {}),
    ("drop_n_last_frames", -1, 0, {}),
    ("down_dims", (), (1,), {}),
    ("down_dims", (16, 0), (1, 1), {}),
    ("num_train_timesteps", 0, 1, {}),
    ("num_inference_steps", 0, 1, {}),
    ("num_inference_steps", 11, 10, {}),
    ("router_modality_dropout", 1.0, 0.0, {}),
    ("router_modality_dropout", -0.1, 0.99, {}),
    ("router_corruptions", ["rgb_blur"], ["tactile_noise"], {}),
    ("router_corruption_prob", 0.0, 1.0, {}),
    ("coordination_lambda", -1.0, 0.0, {}),
    ("coordination_window", 4, 1, {}),
    ("coordination_window", 0, 3, {}),
    ("coordination_last_k_steps", 0, 1, {}),
    ("normalization_min_range", -0.1, 0.0, {}),
    ("normalization_min_std", -1e-3, 0.0, {}),
    ("ema_max_decay", 1.5, 1.0, {}),
    ("ema_max_decay", -0.1, 0.0, {}),
    ("optimizer_lr", 0.0, 1e-12, {}),
]
EXPERT_RULES = [
    ("feature_dim", 0, 1),
    ("vision_backbone", "vit_b_16", "resnet152"),
    ("spatial_softmax_num_keypoints", 0, 1),
    ("resize_shape", (96,), (1, 1)),
    ("resize_shape", (0, 128), None),
    ("crop_shape", (64,), (1, 1)),
    ("crop_shape", (0, 32), None),
    ("point_hidden_dims", (), (1,)),
    ("point_hidden_dims", (64, 0), (1, 1)),
    ("point_channels", "rgb", "xyz"),
    ("workspace_box", ((0.3, -0.3, 0.0), (0.3, 0.3, 0.4)), ((0.3, -0.3, 0.0), (0.30001, 0.3, 0.4))),
    ("workspace_box", ((0.0, 0.0), (1.0, 1.0)), None),
    ("num_points", 0, 1),
    ("point_jitter_std", -0.01, 0.0),
    ("point_translation", -0.01, 0.0),
    ("point_dropout", 1.0, 0.99),
    ("point_dropout", -0.1, 0.0),
    ("tactile_channels", (), (1,)),
    ("tactile_channels", (16, 0), (1, 1)),
]


def error_of(build) -> str:
    with pytest.raises(ValueError) as info:
        build()
    return str(info.value)


def test_every_value_rule_has_a_case():
    # `_value_rules` is private: read here only so that a rule added without a case fails this test.
    config_rules = [name for name, _, _ in HemiDiffConfig()._value_rules()]
    expert_rules = [name for name, _, _ in ExpertSpec().value_rules()]
    assert len(config_rules) == len(set(config_rules))
    assert {case[0] for case in VALUE_RULES} == set(config_rules)
    assert {case[0] for case in EXPERT_RULES} == set(expert_rules)


def case_ids(cases):
    return [f"{case[0]}={case[1]!r}" for case in cases]


@pytest.mark.parametrize(("field", "bad", "good", "overrides"), VALUE_RULES, ids=case_ids(VALUE_RULES))
def test_a_bad_config_value_names_the_field_and_the_value(field, bad, good, overrides):
    message = error_of(lambda: tiny_config(**{field: bad}))
    assert f"`{field}` must be" in message and f"got {bad!r}" in message, message
    assert getattr(tiny_config(**overrides, **{field: good}), field) == good


@pytest.mark.parametrize(("field", "bad", "good"), EXPERT_RULES, ids=case_ids(EXPERT_RULES))
def test_a_bad_expert_value_names_the_expert_the_field_and_the_value(field, bad, good):
    message = error_of(lambda: tiny_config(experts=[ExpertSpec(name="cam", modality="rgb", **{field: bad})]))
    assert f"Expert 'cam': `{field}` must be" in message and f"got {bad!r}" in message, message
    tiny_config(experts=[ExpertSpec(name="cam", modality="rgb", **{field: good})])


MEAN_STD_ACTION = {"ACTION": NormalizationMode.MEAN_STD, "STATE": NormalizationMode.MIN_MAX}
MEAN_STD_STATE = {"ACTION": NormalizationMode.MIN_MAX, "STATE": NormalizationMode.MEAN_STD}
# (case, overrides, fragments the message must hold, overrides on the allowed side of the rule or None)
CONSTRUCTION_ERRORS = [
    ("dpmsolver_clip_range", dict(noise_scheduler_type="DPMSolver", clip_sample_range=2.0),
     ["`noise_scheduler_type=DPMSolver`", "`clip_sample_range`", "2.0"],
     dict(noise_scheduler_type="DPMSolver", clip_sample_range=2.0, clip_sample=False)),
    ("expert_modality", dict(experts=[ExpertSpec(name="s", modality="sonar")]), ["Expert 's'", "modality 'sonar'"],
     None),
    ("modalities", dict(modalities=["sonar"]), ["`modalities`", "'sonar'"], dict(modalities=["tactile"])),
    ("n_action_steps_window", dict(horizon=8, n_obs_steps=2, n_action_steps=8), ["`n_action_steps` (8)", "7"],
     dict(horizon=8, n_obs_steps=2, n_action_steps=7)),
    ("horizon_factor", dict(down_dims=(16, 32, 64), horizon=10), ["`horizon` (10)", "4"],
     dict(down_dims=(16, 32, 64), horizon=12)),
    ("coordination_action_normalisation", dict(normalization_mapping=MEAN_STD_ACTION),
     ["`normalization_mapping`", "ACTION", "MEAN_STD", "--policy.coordination_lambda=0"],
     dict(normalization_mapping=MEAN_STD_ACTION, coordination_lambda=0.0)),
    ("coordination_state_normalisation", dict(normalization_mapping=MEAN_STD_STATE, coordination_mode="proprio"),
     ["`normalization_mapping`", "STATE", "MEAN_STD"], dict(normalization_mapping=MEAN_STD_STATE)),
]
FEATURE_ERRORS = [
    ("overlapping_arms", dict(left_arm_dims=list(range(8))), ["`left_arm_dims`", "`right_arm_dims`", "[7]"], None),
    ("arms_not_partitioning", dict(right_arm_dims=list(range(7, 13))),
     ["`left_arm_dims`", "`right_arm_dims`", str(list(range(7, 13))), "14 action dimensions"], None),
    ("joint_dims_outside_arm", dict(left_arm_joint_dims=[0, 1, 2, 3, 4, 7]),
     ["`left_arm_joint_dims` [0, 1, 2, 3, 4, 7]", "`left_arm_dims`"], dict(left_arm_joint_dims=[0, 1, 2, 3, 4, 6])),
    ("right_joint_dims_outside_arm", dict(right_arm_joint_dims=[0, 8, 9, 10, 11, 12]),
     ["`right_arm_joint_dims` [0, 8, 9, 10, 11, 12]", "`right_arm_dims`"], None),
    ("feature_concat_with_experts", dict(feature_concat=True, experts=[ExpertSpec(name="rgb", modality="rgb")]),
     ["feature_concat", "`experts`"], dict(feature_concat=True)),
    ("unknown_train_experts", dict(train_experts=["sonar"]), ["`train_experts`", "'sonar'"],
     dict(train_experts=["tactile"])),
    ("duplicate_expert_names", dict(experts=[ExpertSpec(name="a", modality="rgb"),
                                             ExpertSpec(name="a", modality="tactile")]), ["['a', 'a']"],
     dict(experts=[ExpertSpec(name="a", modality="rgb"), ExpertSpec(name="b", modality="tactile")])),
    ("router_expert_name", dict(experts=[ExpertSpec(name="router", modality="rgb")]), ["'router'"], None),
    ("unknown_disabled_modality", dict(disabled_modalities=["lidar"]), ["`disabled_modalities`", "'lidar'"],
     dict(disabled_modalities=["rgb"])),
    ("fixed_weight_count", dict(router_mode="fixed", router_fixed_weights=[0.5, 0.5]),
     ["router_mode=fixed", "`router_fixed_weights`", "got 2"],
     dict(router_mode="fixed", router_fixed_weights=[0.5, 0.5, 0.5])),
]


@pytest.mark.parametrize(("case", "overrides", "fragments", "allowed"), CONSTRUCTION_ERRORS,
                         ids=[c[0] for c in CONSTRUCTION_ERRORS])
def test_a_config_that_contradicts_itself_is_refused_at_construction(case, overrides, fragments, allowed):
    message = error_of(lambda: tiny_config(**overrides))
    assert all(f in message for f in fragments), message
    if allowed is not None:
        tiny_config(**allowed)


@pytest.mark.parametrize(("case", "overrides", "fragments", "allowed"), FEATURE_ERRORS,
                         ids=[c[0] for c in FEATURE_ERRORS])
def test_a_config_that_does_not_fit_the_features_is_refused_by_validate_features(case, overrides, fragments, allowed):
    config = tiny_config(**overrides)  # construction accepts it: the dataset's features are needed to judge
    message = error_of(config.validate_features)
    assert all(f in message for f in fragments), message
    if allowed is not None:
        tiny_config(**allowed).validate_features()


def test_negative_fixed_router_weights_are_refused_naming_them():
    message = error_of(lambda: HemiDiffPolicy(tiny_config(router_mode="fixed", router_fixed_weights=[1.0, -1.0, 1.0])))
    assert "`router_fixed_weights`" in message and re.search(r"\[1\.0, -1\.0, 1\.0\]", message), message
