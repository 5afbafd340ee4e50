"""HemiDiff on ALOHA-format data: the hub's camera keys at 480x640, one expert per camera group resized inside the
policy, the 14-dim arm layout, gym-aloha's kinematics; and the errors of data that does not fit."""

import re

import pytest
import torch
from helpers import random_batch, tiny_config
from lerobot.configs.types import FeatureType, PolicyFeature

from lerobot_hemidiff import ExpertSpec, HemiDiffConfig
from lerobot_hemidiff.coordination.kinematics import ROBOTS
from lerobot_hemidiff.modeling_hemidiff import HemiDiffPolicy

CAMERAS = ("cam_high", "cam_low", "cam_left_wrist", "cam_right_wrist")
"""The cameras of the hub's real ALOHA datasets (lerobot/aloha_*)."""
ALOHA_IMAGE = (3, 480, 640)


def aloha_features(cameras=CAMERAS) -> dict[str, PolicyFeature]:
    features = {"observation.state": PolicyFeature(type=FeatureType.STATE, shape=(14,))}
    for camera in cameras:
        features[f"observation.images.{camera}"] = PolicyFeature(type=FeatureType.VISUAL, shape=ALOHA_IMAGE)
    return features


def camera_group_experts() -> list[ExpertSpec]:
    small = dict(resize_shape=(48, 64), feature_dim=8, spatial_softmax_num_keypoints=4)
    return [
        ExpertSpec(name="scene", modality="rgb", input_keys=["observation.images.cam_high", "observation.images.cam_low"],
                   share_camera_encoder=True, **small),
        ExpertSpec(name="wrists", modality="rgb",
                   input_keys=["observation.images.cam_left_wrist", "observation.images.cam_right_wrist"], **small),
    ]


def test_one_expert_per_camera_group_trains_on_480x640_images_resized_in_the_policy():
    config = tiny_config(input_features=aloha_features(), experts=camera_group_experts(), robot_description="gym_aloha",
                         n_obs_steps=1)
    policy = HemiDiffPolicy(config)
    assert [s.name for s in config.experts] == ["scene", "wrists"]
    assert (config.left_arm_dims, config.right_arm_dims) == ([0, 1, 2, 3, 4, 5, 6], [7, 8, 9, 10, 11, 12, 13])
    batch = random_batch(config, batch_size=2)
    loss, _ = policy.forward(batch)
    assert torch.isfinite(loss)
    for expert in policy.model.experts:  # two cameras per expert, each encoded at the resized 48x64 (a 2x2 map)
        encoder = expert.encoder.encoders["rgb"]
        assert encoder.num_cameras == 2 and encoder.image_shape == ALOHA_IMAGE
        assert encoder.camera_encoders[0].pool._in_h * encoder.camera_encoders[0].pool._in_w == 2 * 2


def test_gym_aloha_names_its_kinematics_and_chains_and_a_custom_description_needs_chains(tmp_path):
    config = HemiDiffConfig(robot_description="gym_aloha")
    assert (config.left_arm_chain, config.right_arm_chain) == (ROBOTS["gym_aloha"].chains["left"],
                                                                ROBOTS["gym_aloha"].chains["right"])
    assert config.left_arm_chain == ("vx300s_left", "cali_left_site1")
    assert HemiDiffConfig().left_arm_chain == ROBOTS["gym_bimanual"].chains["left"]
    with pytest.raises(ValueError, match=r"not a packaged robot .*give them with --policy.left_arm_chain"):
        HemiDiffConfig(robot_description=str(tmp_path / "my_robot.xml"))
    given = HemiDiffConfig(robot_description=str(tmp_path / "my_robot.xml"), left_arm_chain=("a", "b"),
                           right_arm_chain=("c", "d"))
    assert (given.left_arm_chain, given.right_arm_chain) == (("a", "b"), ("c", "d"))


def test_experts_naming_cameras_the_dataset_lacks_are_refused_listing_its_keys():
    sim_expert = ExpertSpec(name="rgb", modality="rgb", input_keys=["observation.images.top"])
    message = ("Expert 'rgb': missing observation key 'observation.images.top'; the dataset has modalities ['rgb', "
               "'state'] (observation keys ['observation.state', 'observation.images.cam_high'")
    with pytest.raises(ValueError, match=re.escape(message)):
        HemiDiffPolicy(tiny_config(input_features=aloha_features(), experts=[sim_expert]))


def test_an_action_that_does_not_fit_the_arm_layout_is_refused_naming_the_flags():
    sixteen = {"action": PolicyFeature(type=FeatureType.ACTION, shape=(16,))}
    features = aloha_features(cameras=()) | {"observation.state": PolicyFeature(type=FeatureType.STATE, shape=(16,))}
    message = ("`left_arm_dims` [0, 1, 2, 3, 4, 5, 6] and `right_arm_dims` [7, 8, 9, 10, 11, 12, 13] must partition "
               "the 16 action dimensions (grippers included): set --policy.left_arm_dims and --policy.right_arm_dims")
    with pytest.raises(ValueError, match=re.escape(message)):
        HemiDiffPolicy(tiny_config(input_features=features, output_features=sixteen, modalities=["state"]))
