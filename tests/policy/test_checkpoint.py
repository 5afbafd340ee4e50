"""Checkpoints: exact save/load round trip, guarded loading, hub push with a model card naming the experts."""

from unittest import mock

import pytest
import torch
from helpers import random_batch, tiny_config
from huggingface_hub import ModelCard
from safetensors.torch import load_file, save_file

from lerobot_hemidiff.configuration_hemidiff import HemiDiffConfig
from lerobot_hemidiff.modeling_hemidiff import HemiDiffPolicy


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    torch.manual_seed(0)
    policy = HemiDiffPolicy(tiny_config()).train()
    loss, _ = policy.forward(random_batch(policy.config))
    loss.backward()
    with torch.no_grad():
        for p in policy.model.parameters():
            p.add_(0.01 * torch.randn_like(p))
    policy.update()
    path = tmp_path_factory.mktemp("ckpt")
    policy.save_pretrained(path)
    return policy.eval(), path


def test_round_trip_gives_identical_weights_and_actions(saved):
    policy, path = saved
    loaded = HemiDiffPolicy.from_pretrained(path)
    assert [s.name for s in loaded.config.experts] == [s.name for s in policy.config.experts]
    original, restored = policy.state_dict(), loaded.state_dict()
    assert original.keys() == restored.keys()
    assert all(torch.equal(original[k], restored[k]) for k in original)
    assert int(loaded.ema_updates) == 1
    batch = random_batch(policy.config, with_action=False)
    noise = torch.randn(3, policy.config.horizon, 14)
    assert torch.equal(policy.predict_action_chunk(batch, noise=noise), loaded.predict_action_chunk(batch, noise=noise))


def test_checkpoint_keeps_every_expert_router_and_ema(saved):
    _, path = saved
    keys = load_file(path / "model.safetensors").keys()
    for prefix in ("model.experts.0.", "model.experts.1.", "model.experts.2.", "model.router.",
                   "ema_model.experts.2.", "model.arm_masks", "ema_updates"):
        assert any(k.startswith(prefix) for k in keys), prefix


def test_checkpoint_missing_an_expert_raises(saved, tmp_path):
    _, path = saved
    state = {k: v for k, v in load_file(path / "model.safetensors").items() if ".experts.2." not in k}
    (tmp_path / "config.json").write_text((path / "config.json").read_text())
    save_file(state, tmp_path / "model.safetensors")
    with pytest.raises(ValueError, match=r"missing: .*experts\.2\."):
        HemiDiffPolicy.from_pretrained(tmp_path)


def test_mis_shaped_and_extra_weights_raise(saved, tmp_path):
    _, path = saved
    state = load_file(path / "model.safetensors")
    state["model.arm_masks"] = torch.zeros(2, 13)
    state["model.experts.9.unet.bias"] = torch.zeros(1)
    (tmp_path / "config.json").write_text((path / "config.json").read_text())
    save_file(state, tmp_path / "model.safetensors")
    with pytest.raises(ValueError, match=r"unexpected: model\.experts\.9.*mis-shaped: model\.arm_masks"):
        HemiDiffPolicy.from_pretrained(tmp_path)


def test_corrupt_checkpoint_raises(saved, tmp_path):
    _, path = saved
    (tmp_path / "config.json").write_text((path / "config.json").read_text())
    (tmp_path / "model.safetensors").write_bytes((path / "model.safetensors").read_bytes()[:1000])
    with pytest.raises(ValueError, match="Cannot read HemiDiff checkpoint"):
        HemiDiffPolicy.from_pretrained(tmp_path)


def test_push_to_hub_uploads_weights_and_card_naming_experts(saved):
    policy, _ = saved
    policy.config.repo_id = "user/hemidiff-test"
    cfg = mock.MagicMock()
    cfg.dataset.repo_id = "local/demo"
    uploaded = {}

    def upload_folder(folder_path, allow_patterns, **_):
        from pathlib import Path

        files = sorted(p.name for p in Path(folder_path).iterdir())
        uploaded["files"] = files
        uploaded["card"] = (Path(folder_path) / "README.md").read_text()
        uploaded["patterns"] = allow_patterns
        return mock.MagicMock()

    with mock.patch("lerobot.policies.pretrained.HfApi") as api, mock.patch.object(ModelCard, "validate"):
        api.return_value.create_repo.return_value.repo_id = "user/hemidiff-test"
        api.return_value.upload_folder.side_effect = upload_folder
        policy.push_model_to_hub(cfg)
    assert {"model.safetensors", "config.json", "README.md"} <= set(uploaded["files"])
    assert "## HemiDiff experts" in uploaded["card"]
    for name in ("rgb", "pointcloud", "tactile", "observation.tactile"):
        assert name in uploaded["card"]


@pytest.mark.parametrize("mode", ["uniform", "fixed"])
def test_a_trained_router_is_left_unused_when_evaluation_asks_for_other_weights(saved, mode):
    policy, path = saved
    names = [s.name for s in policy.config.experts]
    config = HemiDiffConfig.from_pretrained(path)  # as lerobot-eval applies `--policy.router_mode=...`
    config.router_mode, config.router_fixed_weights = mode, [1 / len(names)] * len(names)
    loaded = HemiDiffPolicy.from_pretrained(path, config=config)
    assert not any(".router." in k for k in loaded.state_dict())
    weights = {k: v for k, v in loaded.state_dict().items() if k.startswith("model.experts.")}
    assert all(torch.equal(v, policy.state_dict()[k]) for k, v in weights.items())
    loaded.predict_action_chunk(random_batch(loaded.config, with_action=False))
    assert torch.allclose(loaded.last_info["router_weights_left"], torch.full((3, len(names)), 1 / len(names)))
