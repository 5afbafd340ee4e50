"""One RGB expert is LeRobot's DiffusionPolicy: same initial weights, same training steps, same sampled chunk.

Both policies are built right after the same `torch.manual_seed` (as `lerobot-train` and `lerobot-eval` seed before
making the policy) and then draw from the global RNG in the same order: the encoder's random crop, the noise, the
timesteps while training; the initial noise while sampling. HemiDiff's single-expert router has no parameters and
draws nothing, and its composed loss gives no gradient, so with the same optimiser both train identically.
"""

import draccus
import pytest
import torch
from helpers import ACTION_DIM, STATE_DIM, input_features, tiny_config
from lerobot.configs.train import TrainPipelineConfig
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig
from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy
from safetensors.torch import load_file, save_file
from torch import nn

from benchmarks.reproduce.parity import LEROBOT_DIFFUSION_OPTIMIZER
from lerobot_hemidiff.configuration_hemidiff import ExpertSpec, HemiDiffConfig
from lerobot_hemidiff.modeling_hemidiff import HemiDiffPolicy

CAMERA = "observation.images.top"
IMAGE_SHAPE = (3, 48, 64)
CROP = (44, 60)
SEED = 7
STEPS = 5
BATCH = 4
SHARED = dict(
    down_dims=(16, 32), diffusion_step_embed_dim=16, n_groups=4, horizon=8, n_action_steps=4,
    prediction_type="sample", noise_scheduler_type="DDIM", num_inference_steps=5, device="cpu", push_to_hub=False,
)
"""Settings given to both policies (everything else: each config's default, equal where it matters)."""
PARAMETER_PREFIXES = {
    "model.experts.0.encoder.encoders.rgb.camera_encoders.0.": "diffusion.rgb_encoder.0.",
    "model.experts.0.unet.": "diffusion.unet.",
}
"""HemiDiff's expert parameter names -> LeRobot diffusion's (both lerobot's DiffusionRgbEncoder and U-Net)."""


def features() -> tuple[dict, dict]:
    inputs = {
        "observation.state": PolicyFeature(type=FeatureType.STATE, shape=(STATE_DIM,)),
        CAMERA: PolicyFeature(type=FeatureType.VISUAL, shape=IMAGE_SHAPE),
    }
    return inputs, {"action": PolicyFeature(type=FeatureType.ACTION, shape=(ACTION_DIM,))}


def build_reference() -> DiffusionPolicy:
    inputs, outputs = features()
    torch.manual_seed(SEED)
    return DiffusionPolicy(DiffusionConfig(input_features=inputs, output_features=outputs, crop_shape=CROP,
                                           pretrained_backbone_weights=None, use_group_norm=True, **SHARED))


def build_hemidiff() -> HemiDiffPolicy:
    inputs, outputs = features()
    torch.manual_seed(SEED)
    return HemiDiffPolicy(HemiDiffConfig(input_features=inputs, output_features=outputs, use_ema=False,
                                         experts=[ExpertSpec(name="rgb", modality="rgb", crop_shape=CROP)], **SHARED))


def as_reference_names(policy: HemiDiffPolicy) -> dict[str, torch.Tensor]:
    """HemiDiff's parameters under LeRobot diffusion's names (a parameter outside the map fails the test)."""
    named = {}
    for name, value in policy.named_parameters():
        prefix = next((p for p in PARAMETER_PREFIXES if name.startswith(p)), None)
        assert prefix is not None, f"HemiDiff parameter {name} has no LeRobot diffusion analog"
        named[PARAMETER_PREFIXES[prefix] + name[len(prefix):]] = value.detach()
    return named


def assert_same_parameters(reference: DiffusionPolicy, hemidiff: HemiDiffPolicy) -> None:
    mine, theirs = as_reference_names(hemidiff), {k: v.detach() for k, v in reference.named_parameters()}
    assert mine.keys() == theirs.keys()
    different = [k for k in theirs if not torch.equal(mine[k], theirs[k])]
    assert not different, different


def batches() -> list[dict[str, torch.Tensor]]:
    gen = torch.Generator().manual_seed(0)
    n_obs, horizon = 2, SHARED["horizon"]
    return [{
        "observation.state": torch.rand(BATCH, n_obs, STATE_DIM, generator=gen) * 2 - 1,
        CAMERA: torch.rand(BATCH, n_obs, *IMAGE_SHAPE, generator=gen),
        "action": torch.rand(BATCH, horizon, ACTION_DIM, generator=gen) * 2 - 1,
        "action_is_pad": torch.zeros(BATCH, horizon, dtype=torch.bool),
    } for _ in range(STEPS)]


def train(policy, denoising_loss) -> list[float]:
    """STEPS Adam steps with LeRobot diffusion's optimiser preset and lerobot-train's gradient clipping, random crop
    on; the denoising loss of every step."""
    policy.train()
    params = list(policy.get_optim_params())
    optimizer = torch.optim.Adam(params, lr=1e-4, betas=(0.95, 0.999), eps=1e-8, weight_decay=1e-6)
    losses = []
    for batch in batches():
        loss, info = policy.forward(dict(batch))
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 10.0)
        optimizer.step()
        optimizer.zero_grad()
        losses.append(denoising_loss(loss, info))
    return losses


def test_a_single_rgb_expert_starts_from_lerobot_diffusions_weights_and_rng_state():
    reference = build_reference()
    after_reference = torch.get_rng_state()
    hemidiff = build_hemidiff()
    assert torch.equal(torch.get_rng_state(), after_reference)
    assert list(hemidiff.model.router.parameters()) == []
    assert_same_parameters(reference, hemidiff)


def test_a_single_rgb_expert_trains_as_lerobot_diffusion():
    reference = build_reference()
    reference_losses = train(reference, lambda loss, info: loss.item())
    hemidiff = build_hemidiff()
    hemidiff_losses = train(hemidiff, lambda loss, info: info["loss_rgb"])
    assert hemidiff_losses == pytest.approx(reference_losses, rel=1e-6)
    mine, theirs = as_reference_names(hemidiff), dict(reference.named_parameters())
    assert all(torch.allclose(mine[k], theirs[k].detach(), rtol=1e-5, atol=1e-7) for k in theirs)


def test_a_single_rgb_expert_samples_lerobot_diffusions_chunk():
    observation = {k: v for k, v in batches()[0].items() if k.startswith("observation.")}
    reference = build_reference().eval()
    expected = reference.predict_action_chunk(observation)
    hemidiff = build_hemidiff().eval()
    chunk = hemidiff.predict_action_chunk(observation)
    assert chunk.shape == (BATCH, SHARED["n_action_steps"], ACTION_DIM)
    assert torch.allclose(chunk, expected, rtol=1e-5, atol=1e-5)


def state_expert_config(**overrides) -> HemiDiffConfig:
    """One proprioception expert: the cheapest single-expert policy."""
    features = input_features(images=0, pointcloud=False, tactile=False)
    return tiny_config(input_features=features, modalities=["state"], **overrides)


def test_a_single_expert_checkpoint_with_a_router_mlp_loads(tmp_path):
    """Checkpoints saved while a single expert still had a router MLP (`model.router.net.*` and its EMA copy)."""
    config = state_expert_config(use_ema=True)
    policy = HemiDiffPolicy(config)
    policy.save_pretrained(tmp_path)
    hidden = config.router_hidden_dim
    mlp = nn.Sequential(nn.Linear(policy.model.experts[0].encoder.output_dim + 1, hidden), nn.Mish(),
                        nn.Linear(hidden, hidden), nn.Mish(), nn.Linear(hidden, 2))
    state = load_file(tmp_path / "model.safetensors")
    old = {f"{model}.router.net.{k}": v.clone() for model in ("model", "ema_model")
           for k, v in mlp.state_dict().items()}
    save_file(state | old, tmp_path / "model.safetensors")
    loaded = HemiDiffPolicy.from_pretrained(tmp_path)
    restored = loaded.state_dict()
    assert restored.keys() == state.keys()
    assert all(torch.equal(restored[k], v) for k, v in state.items())


def test_training_only_the_router_of_a_single_expert_is_refused():
    policy = HemiDiffPolicy(state_expert_config(train_router_only=True))
    with pytest.raises(ValueError, match=r"train_router_only=true` with the single expert \['state'\].*"
                                         r"--policy.train_router_only=false"):
        policy.get_optim_params()


def test_the_parity_variants_optimizer_flags_are_lerobot_diffusions_presets():
    """`hemidiff_rgb_lerobot_optim`'s flags, parsed by lerobot-train's own config, give DiffusionConfig's presets."""
    parsed = draccus.parse(TrainPipelineConfig, args=[*LEROBOT_DIFFUSION_OPTIMIZER, "--dataset.repo_id=local/tiny"])
    defaults = DiffusionConfig()
    assert not parsed.use_policy_training_preset
    assert parsed.optimizer == defaults.get_optimizer_preset()
    assert parsed.scheduler == defaults.get_scheduler_preset()
