"""What router training corruptions are for: a router trained alone with `router_corruptions` learns to give less
weight to the expert whose modality is corrupted, on the corrupted samples only.

The task: a latent z (one number per tactile pad) that the tactile pads carry exactly and `observation.state` carries
with noise; the action chunk is a fixed linear function of z. A tactile and a state expert are trained normally, then
a fresh router alone with `tactile_dead_pad` on half of its samples. A dead pad hides one component of z from the
tactile expert, so the router must move weight from the tactile expert to the state expert there and only there.
"""

import torch
from helpers import tiny_config
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.utils.constants import ACTION, OBS_STATE

from lerobot_hemidiff.corruptions import BatchCorruptions, keys_by_modality
from lerobot_hemidiff.modeling_hemidiff import HemiDiffPolicy

TACTILE = "observation.tactile"
PADS = 4
"""Tactile pads, one component of z each."""
FEATURES = {OBS_STATE: PolicyFeature(type=FeatureType.STATE, shape=(14,)),
            TACTILE: PolicyFeature(type=FeatureType.STATE, shape=(4, 4, PADS))}
STATS = {TACTILE: {"min": torch.zeros(PADS), "max": torch.ones(PADS)}}
"""Pads min-max from 0 mm (a dead pad's reading) to 1 mm: the raw units of `tactile_dead_pad`."""
STATE_NOISE = 0.5
"""Std of the noise on the state's copies of z: the state expert is worse than the tactile expert on clean pads and
better than it with a dead pad."""
CORRUPTION = "tactile_dead_pad"
MARGIN = 0.2
"""Least drop of the tactile expert's mean weight from clean to dead-pad samples, per arm: a router trained with the
corruption drops it by more than twice this, one trained without it not at all."""
SEED, BATCH, HELD_OUT = 0, 32, 256
EXPERT_STEPS, ROUTER_STEPS, LR = 200, 100, 3e-3


def window(x: torch.Tensor) -> torch.Tensor:
    """(B, ...) -> (B, 2, ...): the same observation at both steps of the window."""
    return x[:, None].expand(x.shape[0], 2, *x.shape[1:]).clone()


def task_batch(size: int, gen: torch.Generator, mixing: torch.Tensor) -> dict:
    """A normalised batch (B, n_obs_steps=2, ...): pads in [-0.25, 0.75] (never a dead pad's -1), the same
    observation over the window, actions z @ mixing at every step of the chunk."""
    z = torch.rand(size, PADS, generator=gen) * 2 - 1
    state = z.repeat(1, 4)[:, :14] + STATE_NOISE * torch.randn(size, 14, generator=gen)
    pads = (0.25 + 0.5 * z)[:, None, None, :].expand(size, *FEATURES[TACTILE].shape)
    return {OBS_STATE: window(state), TACTILE: window(pads),
            ACTION: (z @ mixing)[:, None, :].expand(size, 8, 14).clone(),
            f"{ACTION}_is_pad": torch.zeros(size, 8, dtype=torch.bool)}


def policy_of(**overrides) -> HemiDiffPolicy:
    """A tactile and a state expert predicting the clean chunk (the experts' errors are the actions' errors), without
    EMA (the trained weights are the sampled ones), 2 reverse steps to read the router weights."""
    config = tiny_config(input_features=FEATURES, modalities=["tactile", "state"], prediction_type="sample",
                         down_dims=(16,), use_ema=False, router_modality_dropout=0.0, coordination_lambda=0.0,
                         num_inference_steps=2, **overrides)
    return HemiDiffPolicy(config, dataset_stats=STATS)


def train(policy: HemiDiffPolicy, steps: int, gen: torch.Generator, mixing: torch.Tensor) -> None:
    optimizer = torch.optim.AdamW(policy.get_optim_params(), lr=LR)
    policy.train()
    for _ in range(steps):
        loss, _ = policy.forward(task_batch(BATCH, gen, mixing))
        loss.backward()
        optimizer.step()
        optimizer.zero_grad()


@torch.no_grad()
def expert_errors(policy: HemiDiffPolicy, batch: dict) -> dict[str, float]:
    """Each expert's mean squared error of the clean chunk, from one noisy sample of it."""
    actions = batch[ACTION]
    conds, _ = policy.model.encode(batch)
    timesteps = torch.randint(0, policy.config.num_train_timesteps, (actions.shape[0],))
    noisy = policy.noise_scheduler.add_noise(actions, torch.randn_like(actions), timesteps)
    predicted = policy.model.expert_noise(noisy, timesteps, conds)
    return {name: float(((predicted[i] - actions) ** 2).mean()) for i, name in enumerate(policy.expert_names)}


def tactile_weight(policy: HemiDiffPolicy, batch: dict) -> tuple[float, float]:
    """The tactile expert's mean router weight (left arm, right arm) on `batch`, as the policy records it."""
    policy.eval().predict_action_chunk({k: v for k, v in batch.items() if not k.startswith(ACTION)})
    i = policy.expert_names.index("tactile")
    return tuple(float(policy.last_info[f"router_weights_{arm}"][:, i].mean()) for arm in ("left", "right"))


def router_weights(router_corruptions: list[str], seed: int = SEED) -> dict[str, tuple[float, float]]:
    """The tactile expert's weights on held-out samples, clean and with a dead pad, before and after router-only
    training with `router_corruptions` at probability 0.5."""
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    mixing = (torch.rand(PADS, 14, generator=gen) * 2 - 1) / 2
    experts = policy_of()
    train(experts, EXPERT_STEPS, gen, mixing)
    clean = task_batch(HELD_OUT, gen, mixing)
    dead, _ = BatchCorruptions([CORRUPTION], 1.0, keys_by_modality(experts.config.experts, FEATURES), FEATURES,
                               experts.config.normalization_mapping, STATS)(clean)
    on_clean, on_dead = expert_errors(experts, clean), expert_errors(experts, dead)
    assert on_clean["tactile"] < on_clean["state"] < on_dead["tactile"], (on_clean, on_dead)  # the router must
    router = policy_of(train_router_only=True, router_corruptions=router_corruptions, router_corruption_prob=0.5)
    router.model.experts.load_state_dict(experts.model.experts.state_dict())
    weights = {"untrained clean": tactile_weight(router, clean)}
    train(router, ROUTER_STEPS, gen, mixing)
    return {**weights, "clean": tactile_weight(router, clean), "dead pad": tactile_weight(router, dead)}


def test_a_router_trained_with_dead_pads_weighs_the_tactile_expert_down_on_dead_pads_only():
    weights = router_weights([CORRUPTION])
    for arm in range(2):
        assert weights["dead pad"][arm] < weights["clean"][arm] - MARGIN, weights
        assert weights["clean"][arm] >= weights["untrained clean"][arm], weights
