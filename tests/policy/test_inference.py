"""Inference: determinism given noise, shapes, once-per-chunk encoders, once-per-step U-Nets, queues, bad input."""

import pytest
import torch
from helpers import input_features, random_batch, tiny_config

from lerobot_hemidiff import modeling_hemidiff as modeling
from lerobot_hemidiff.configuration_hemidiff import ExpertSpec
from lerobot_hemidiff.modeling_hemidiff import HemiDiffPolicy
from lerobot_hemidiff.sampling import make_noise_scheduler


@pytest.fixture(scope="module")
def policy():
    torch.manual_seed(0)
    return HemiDiffPolicy(tiny_config()).eval()


def test_predict_is_deterministic_given_noise_and_shaped(policy):
    batch = random_batch(policy.config, with_action=False)
    noise = torch.randn(3, policy.config.horizon, 14)
    first = policy.predict_action_chunk(batch, noise=noise)
    second = policy.predict_action_chunk(batch, noise=noise.clone())
    assert first.shape == (3, policy.config.n_action_steps, 14)
    assert torch.isfinite(first).all()
    assert torch.equal(first, second)
    other = policy.predict_action_chunk(batch, noise=torch.randn_like(noise))
    assert not torch.equal(first, other)


def test_encoders_run_once_per_chunk_unets_once_per_step(policy, monkeypatch):
    counts = {"encoder": 0, "router": 0, "film": 0, "batched_unets": 0}

    def counter(name):
        def hook(*_):
            counts[name] += 1
        return hook

    model = policy.ema_model
    handles = [e.encoder.register_forward_hook(counter("encoder")) for e in model.experts]
    handles.append(model.router.register_forward_hook(counter("router")))
    ensemble = model.ensemble
    assert ensemble.batched
    for name, key in (("film", "film"), ("convolve", "batched_unets")):
        original = getattr(ensemble, name)

        def wrapped(*args, _original=original, _key=key, **kwargs):
            counts[_key] += 1
            return _original(*args, **kwargs)

        monkeypatch.setattr(ensemble, name, wrapped)
    try:
        policy.predict_action_chunk(random_batch(policy.config, with_action=False))
    finally:
        for h in handles:
            h.remove()
    # Encoders, router and the FiLM conditioning of the whole schedule once per chunk; all experts' U-Nets as one
    # batched computation per denoising step.
    assert counts == {"encoder": len(model.experts), "router": 1, "film": 1,
                      "batched_unets": policy.config.num_train_timesteps}


def test_select_action_replans_every_n_action_steps(policy):
    policy.reset()
    calls = []
    original = policy.predict_action_chunk

    def spy(*args, **kwargs):
        calls.append(1)
        return original(*args, **kwargs)

    policy.predict_action_chunk = spy
    n = policy.config.n_action_steps
    try:
        batch = {k: v[:, -1] for k, v in random_batch(policy.config, with_action=False).items()}
        noise = torch.randn(3, policy.config.horizon, 14)
        actions = [policy.select_action(batch, noise=noise) for _ in range(2 * n)]
    finally:
        del policy.predict_action_chunk
    assert len(calls) == 2
    # The returned actions are the chunk's actions in order (one chunk per n_action_steps calls).
    stacked = {k: torch.stack([v] * policy.config.n_obs_steps, dim=1) for k, v in batch.items()}
    chunk = policy.predict_action_chunk(stacked, noise=noise)
    for step, action in enumerate(actions):
        assert torch.equal(action, chunk[:, step % n]), step


def test_nan_state_raises(policy):
    batch = random_batch(policy.config, with_action=False)
    batch["observation.state"][0, 0, 3] = float("nan")
    with pytest.raises(ValueError, match="observation.state.*NaN"):
        policy.predict_action_chunk(batch)


def test_missing_state_raises(policy):
    batch = random_batch(policy.config, with_action=False)
    del batch["observation.state"]
    with pytest.raises(ValueError, match="Missing observation key 'observation.state'"):
        policy.predict_action_chunk(batch)


def test_wrong_image_shape_raises_naming_key(policy):
    batch = random_batch(policy.config, with_action=False)
    batch["observation.images.cam0"] = torch.rand(3, 2, 3, 32, 32)
    with pytest.raises(ValueError, match="observation.images.cam0"):
        policy.predict_action_chunk(batch)


def test_validate_features_errors():
    with pytest.raises(ValueError, match="missing observation key 'observation.depth'"):
        HemiDiffPolicy(tiny_config(experts=[ExpertSpec(name="d", modality="pointcloud", input_keys=["observation.depth"])]))
    with pytest.raises(ValueError, match="(?i)unknown modality 'sonar'"):
        tiny_config(modalities=["sonar"])
    with pytest.raises(ValueError, match="must partition the 14 action dimensions"):
        HemiDiffPolicy(tiny_config(left_arm_dims=[0, 1, 2], right_arm_dims=[7, 8]))
    with pytest.raises(ValueError, match="missing observation key observation.tactile"):
        HemiDiffPolicy(tiny_config(input_features=input_features(tactile=False), experts=[
            ExpertSpec(name="tac", modality="tactile")]))
    with pytest.raises(ValueError, match="unknown experts"):
        HemiDiffPolicy(tiny_config(disabled_modalities=["lidar"]))


def test_default_experts_follow_dataset_features():
    config = tiny_config(input_features=input_features(images=2, pointcloud=False))
    HemiDiffPolicy(config)
    assert [(s.name, s.input_keys) for s in config.experts] == [
        ("rgb", ["observation.images.cam0", "observation.images.cam1"]),
        ("tactile", ["observation.tactile"]),
    ]
    concat = tiny_config(feature_concat=True)
    HemiDiffPolicy(concat)
    assert len(concat.experts) == 1 and concat.experts[0].modality == "concat"
    assert set(concat.experts[0].input_keys) == {
        "observation.images.cam0", "observation.pointcloud", "observation.tactile"}


def test_feature_concat_zero_fills_a_missing_modality():
    torch.manual_seed(0)
    policy = HemiDiffPolicy(tiny_config(feature_concat=True)).eval()
    batch = random_batch(policy.config, with_action=False)
    noise = torch.randn(3, policy.config.horizon, 14)
    real = policy.predict_action_chunk(batch, noise=noise)
    zeros = policy.predict_action_chunk({**batch, "observation.tactile": torch.zeros_like(batch["observation.tactile"])},
                                        noise=noise)
    del batch["observation.tactile"]
    missing = policy.predict_action_chunk(batch, noise=noise)
    assert torch.equal(missing, zeros)
    assert not torch.allclose(missing, real)


def test_scheduler_choices_and_the_dpmsolver_clip_range_are_validated():
    with pytest.raises(ValueError, match=r"`noise_scheduler_type` must be one of \('DDPM', 'DDIM', 'DPMSolver'\)"):
        tiny_config(noise_scheduler_type="Euler")
    with pytest.raises(ValueError, match=r"DPMSolver.*`clip_sample_range` must be 1.0.*got 2.0"):
        tiny_config(noise_scheduler_type="DPMSolver", clip_sample_range=2.0)
    scheduler = make_noise_scheduler(tiny_config(noise_scheduler_type="DPMSolver"))
    assert scheduler.config.algorithm_type == "dpmsolver++" and scheduler.config.thresholding


def test_the_returned_chunk_starts_at_the_current_observation_step(policy, monkeypatch):
    horizon, n = policy.config.horizon, policy.config.n_action_steps
    trajectory = torch.arange(horizon, dtype=torch.float32)[None, :, None].expand(3, horizon, 14)
    monkeypatch.setattr(modeling, "reverse_diffusion", lambda *args, **kwargs: trajectory)
    chunk = policy.predict_action_chunk(random_batch(policy.config, with_action=False))
    start = policy.config.n_obs_steps - 1  # the action at the current (last) observation step
    assert torch.equal(chunk, trajectory[:, start : start + n])


def test_a_modality_that_disappears_mid_episode_is_masked_not_served_stale(policy):
    policy.reset()
    n = policy.config.n_action_steps
    batch = {k: v[:, -1] for k, v in random_batch(policy.config, with_action=False).items()}
    tactile = policy.expert_names.index("tactile")
    for _ in range(n):
        policy.select_action(batch)
    assert bool((policy.last_info["router_weights_left"][:, tactile] > 0).all())
    without = {k: v for k, v in batch.items() if k != "observation.tactile"}
    policy.select_action(without)  # the second chunk is planned without tactile
    assert torch.equal(policy.last_info["router_weights_left"][:, tactile], torch.zeros(3))
    assert torch.equal(policy.last_info["router_weights_right"][:, tactile], torch.zeros(3))


def test_reset_restarts_the_episode_step_the_time_reference_reads(policy):
    n = policy.config.n_action_steps
    seen, original = [], policy.guide_factory
    policy.guide_factory = lambda p, batch: seen.append(p._episode_step)  # returns None: unguided
    try:
        batch = {k: v[:, -1] for k, v in random_batch(policy.config, with_action=False).items()}
        for _episode in range(2):
            policy.reset()
            for _ in range(2 * n):
                policy.select_action(batch)
    finally:
        policy.guide_factory = original
    assert seen == [0, n, 0, n]
