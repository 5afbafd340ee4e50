"""Training: expert independence, router isolation, padding mask, per-expert modality availability, EMA."""

import pytest
import torch
from helpers import random_batch, tiny_config

from lerobot_hemidiff.composition import compose_noise
from lerobot_hemidiff.ema import ema_decay
from lerobot_hemidiff.modeling_hemidiff import HemiDiffPolicy, _masked_mse


def grads(loss, params):
    return torch.autograd.grad(loss, params, retain_graph=True, allow_unused=True)


@pytest.fixture(scope="module")
def policy():
    torch.manual_seed(0)
    return HemiDiffPolicy(tiny_config(router_modality_dropout=0.0)).train()


def test_gradient_to_each_expert_equals_gradient_of_its_own_loss(policy):
    batch = random_batch(policy.config)
    losses, _ = policy.compute_losses(batch)
    total = torch.stack(list(losses.values())).sum()
    for i, name in enumerate(policy.expert_names):
        params = list(policy.model.experts[i].parameters())
        from_total = grads(total, params)
        from_own = grads(losses[name], params)
        for g_total, g_own in zip(from_total, from_own):
            assert g_own is not None
            assert torch.allclose(g_total, g_own, atol=1e-6)
        for j, other in enumerate(policy.expert_names):
            if j != i:
                for g in grads(losses[other], params):
                    assert g is None or torch.count_nonzero(g) == 0


def test_router_loss_reaches_only_the_router(policy):
    losses, _ = policy.compute_losses(random_batch(policy.config))
    router_params = list(policy.model.router.parameters())
    assert any(torch.count_nonzero(g) > 0 for g in grads(losses["router"], router_params))
    expert_params = [p for e in policy.model.experts for p in e.parameters()]
    for g in grads(losses["router"], expert_params):
        assert g is None or torch.count_nonzero(g) == 0
    for name in policy.expert_names:
        for g in grads(losses[name], router_params):
            assert g is None or torch.count_nonzero(g) == 0


def test_forward_reports_per_expert_losses_and_router_weights(policy):
    loss, info = policy.forward(random_batch(policy.config))
    assert loss.ndim == 0 and torch.isfinite(loss)
    for name in policy.expert_names:
        assert info[f"loss_{name}"] > 0
    assert "loss_router" in info
    for arm in ("left", "right"):
        total = sum(info[f"router_w_{arm}_{n}"] for n in policy.expert_names)
        assert total == pytest.approx(1.0, abs=1e-5)
    assert sum(info[f"loss_{n}"] for n in [*policy.expert_names, "router"]) == pytest.approx(loss.item(), rel=1e-5)


def losses_without_and_with_padding(policy):
    """The policy's losses on one batch, then on the same batch (same noise) with its last actions marked padded."""
    batch = random_batch(policy.config)
    torch.manual_seed(1)
    unpadded, _ = policy.compute_losses(batch)
    batch["action_is_pad"][:, 4:] = True
    torch.manual_seed(1)
    padded, _ = policy.compute_losses(batch)
    return unpadded, padded


def test_padded_actions_are_masked_out_of_the_loss_when_asked(policy):
    prediction, target = torch.zeros(2, 4, 3), torch.ones(2, 4, 3)
    target[:, 2:] = 100.0  # padded steps
    weight = torch.tensor([[1.0, 1.0, 0.0, 0.0]] * 2)
    assert _masked_mse(prediction, target, weight).item() == pytest.approx(1.0)
    torch.manual_seed(0)
    masking = HemiDiffPolicy(tiny_config(router_modality_dropout=0.0, do_mask_loss_for_padding=True)).train()
    unpadded, padded = losses_without_and_with_padding(masking)
    assert all(not torch.allclose(unpadded[k], padded[k]) for k in unpadded)


def test_by_default_padded_actions_are_trained_on_like_lerobots_diffusion(policy):
    assert policy.config.do_mask_loss_for_padding is False
    unpadded, padded = losses_without_and_with_padding(policy)
    assert all(torch.equal(unpadded[k], padded[k]) for k in unpadded)


def test_expert_trains_only_on_frames_with_its_modality(policy):
    batch = random_batch(policy.config)
    batch["observation.tactile"][0] = float("nan")
    losses = seeded_losses(policy, batch)
    assert all(torch.isfinite(v) for v in losses.values())
    params = list(policy.model.experts[2].parameters())
    for g in grads(losses["tactile"], params):
        assert g is None or torch.isfinite(g).all()
    # Sample 0 is masked for the tactile expert only: its data moves the other experts' losses, not tactile's.
    changed = {k: v.clone() for k, v in batch.items()}
    changed["observation.state"][0] += 0.5
    changed_losses = seeded_losses(policy, changed)
    assert torch.equal(changed_losses["tactile"], losses["tactile"])
    for name in ("rgb", "pointcloud"):
        assert not torch.allclose(changed_losses[name], losses[name])
    del batch["observation.tactile"]
    losses, _ = policy.compute_losses(batch)
    assert losses["tactile"].item() == 0.0


def seeded_losses(policy, batch):
    """compute_losses with the same noise and timesteps on every call."""
    torch.manual_seed(0)
    return policy.compute_losses(batch)[0]


def test_optim_params_exclude_ema_copy(policy):
    ids = {id(p) for p in policy.get_optim_params()}
    assert ids == {id(p) for p in policy.model.parameters()}
    assert not any(id(p) in ids for p in policy.ema_model.parameters())


def test_ema_schedule_and_update():
    assert ema_decay(0, 0.75, 0.9999) == 0.0
    assert ema_decay(10, 0.75, 0.9999) == pytest.approx(1 - 11**-0.75)
    assert ema_decay(10**9, 0.75, 0.9999) == 0.9999
    policy = HemiDiffPolicy(tiny_config()).train()
    param = next(policy.model.router.parameters())
    with torch.no_grad():
        param.add_(1.0)
    policy.update()  # decay 0: copy
    assert torch.equal(next(policy.ema_model.router.parameters()), param)
    with torch.no_grad():
        param.add_(1.0)
    policy.update()  # decay 1 - 2**-0.75
    ema_param = next(policy.ema_model.router.parameters())
    d = 1 - 2**-0.75
    assert torch.allclose(ema_param, d * (param - 1.0) + (1 - d) * param, atol=1e-6)
    assert int(policy.ema_updates) == 2


def test_router_only_training_leaves_every_expert_parameter_bitwise_unchanged():
    torch.manual_seed(0)
    policy = HemiDiffPolicy(tiny_config(train_router_only=True)).train()
    before = {k: v.clone() for k, v in policy.model.experts.state_dict().items()}
    with torch.no_grad():  # EMA experts differ from the raw ones (as in any checkpoint after training)
        for p in policy.ema_model.experts.parameters():
            p.add_(0.01)
    ema_before = {k: v.clone() for k, v in policy.ema_model.experts.state_dict().items()}
    optimizer = torch.optim.AdamW(policy.get_optim_params(), lr=1e-2, weight_decay=0.1)
    assert {id(p) for p in policy.get_optim_params()} == {id(p) for p in policy.model.router.parameters()}
    for seed in range(2):
        loss, info = policy.forward(random_batch(policy.config, seed=seed))
        loss.backward()
        optimizer.step()
        optimizer.zero_grad()
        policy.update()
    assert set(info) >= {"loss_router"} and "loss_rgb" not in info
    after = policy.model.experts.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before)
    ema_after = policy.ema_model.experts.state_dict()
    assert all(torch.equal(ema_before[k], ema_after[k]) for k in ema_before)


def test_router_only_training_weighs_the_experts_the_policy_samples_with():
    """The router's composed loss uses the EMA experts (what `predict_action_chunk` samples with), not the raw ones."""
    policy = HemiDiffPolicy(tiny_config(train_router_only=True, router_modality_dropout=0.0)).train()
    with torch.no_grad():
        for p in policy.ema_model.experts.parameters():
            p.add_(0.05)
    batch = random_batch(policy.config)

    def router_loss(experts) -> torch.Tensor:
        torch.manual_seed(0)
        conds, available = experts.encode(batch)
        noise = torch.randn_like(batch["action"])
        timesteps = torch.randint(0, policy.noise_scheduler.config.num_train_timesteps, (noise.shape[0],))
        eps = experts.expert_noise(policy.noise_scheduler.add_noise(batch["action"], noise, timesteps), timesteps, conds)
        weights = policy.model.router(conds, available)
        return _masked_mse(compose_noise(eps, *weights, policy.model.arm_masks), noise, torch.ones(noise.shape[:2]))

    torch.manual_seed(0)
    losses, _ = policy.compute_losses(batch)
    assert torch.allclose(losses["router"], router_loss(policy.ema_model))
    assert not torch.allclose(losses["router"], router_loss(policy.model))


def test_train_experts_builds_only_the_named_experts():
    config = tiny_config(train_experts=["tactile"])
    policy = HemiDiffPolicy(config)
    assert policy.expert_names == ["tactile"]
    with pytest.raises(ValueError, match="unknown experts"):
        HemiDiffPolicy(tiny_config(train_experts=["sonar"]))


def test_sample_prediction_trains_every_expert_and_the_router_on_the_clean_chunk():
    torch.manual_seed(0)
    policy = HemiDiffPolicy(tiny_config(prediction_type="sample", router_modality_dropout=0.0)).train()
    batch = random_batch(policy.config)
    torch.manual_seed(1)
    losses, weights = policy.compute_losses(batch)
    torch.manual_seed(1)  # the same noise and timesteps again: rebuild the experts' predictions by hand
    noise = torch.randn_like(batch["action"])
    timesteps = torch.randint(0, policy.config.num_train_timesteps, (noise.shape[0],))
    noisy = policy.noise_scheduler.add_noise(batch["action"], noise, timesteps)
    conds, _ = policy.model.encode(batch)
    predictions = policy.model.expert_noise(noisy, timesteps, conds)
    for i, name in enumerate(policy.expert_names):
        assert losses[name].item() == pytest.approx((predictions[i] - batch["action"]).pow(2).mean().item(), rel=1e-5)
        assert losses[name].item() != pytest.approx((predictions[i] - noise).pow(2).mean().item(), rel=1e-3)
    composed = compose_noise(predictions, *weights, policy.model.arm_masks)
    assert losses["router"].item() == pytest.approx((composed - batch["action"]).pow(2).mean().item(), rel=1e-5)
