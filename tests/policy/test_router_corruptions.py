"""Router training corruptions (`router_corruptions`): each corruption changes only its own modality's keys, in the
way it names, at most one modality per sample, the same over a sample's observation window, deterministically by
seed; evaluation never applies them; router-only training with them leaves every expert bitwise unchanged; a name
that does not exist, one of a modality no expert reads, corruptions without router-only training and raw-unit
corruptions without statistics are refused naming the allowed values or the fix."""

import pytest
import torch
from helpers import random_batch, tiny_config
from lerobot.configs.types import FeatureType, PolicyFeature

from lerobot_hemidiff.corruptions import CORRUPTIONS, BatchCorruptions
from lerobot_hemidiff.modalities import SENSOR_MODALITIES
from lerobot_hemidiff.modeling_hemidiff import HemiDiffPolicy

CAMERA = "observation.images.cam0"
KEYS = {"rgb": [CAMERA], "pointcloud": ["observation.pointcloud"], "semantic": ["observation.semantic"],
        "tactile": ["observation.tactile"]}
"""One key per sensor modality."""
FEATURES = {
    "observation.state": PolicyFeature(type=FeatureType.STATE, shape=(14,)),
    CAMERA: PolicyFeature(type=FeatureType.VISUAL, shape=(3, 32, 32)),
    "observation.pointcloud": PolicyFeature(type=FeatureType.STATE, shape=(64, 6)),
    "observation.semantic": PolicyFeature(type=FeatureType.STATE, shape=(64, 6)),
    "observation.tactile": PolicyFeature(type=FeatureType.STATE, shape=(8, 8, 4)),
}
NORM_MAP = tiny_config().normalization_mapping
MEAN, STD = torch.tensor([0.4, 0.5, 0.6]).view(3, 1, 1), torch.tensor([0.2, 0.25, 0.3]).view(3, 1, 1)
PAD_MAX_MM = torch.tensor([2.0, 1.0, 3.0, 4.0])
STATS = {CAMERA: {"mean": MEAN, "std": STD}, "observation.tactile": {"min": torch.zeros(4), "max": PAD_MAX_MM}}
"""The raw-unit keys' statistics: camera pixels mean-std, pads min-max from 0 mm."""
OBS_STEPS = 2


def batch_of(size: int, seed: int = 0, same_frames: bool = False) -> dict:
    """A normalised batch (B, 2, ...): images within the [0, 1] pixels, the rest in [-1, 1]; `same_frames` repeats
    the first observation step."""
    gen = torch.Generator().manual_seed(seed)
    steps = 1 if same_frames else OBS_STEPS
    batch = {k: torch.rand(size, steps, *ft.shape, generator=gen) * 2 - 1 for k, ft in FEATURES.items()}
    batch[CAMERA] = (torch.rand(size, steps, 3, 32, 32, generator=gen) * 0.9 + 0.05 - MEAN) / STD
    if same_frames:
        batch = {k: v.expand(-1, OBS_STEPS, *v.shape[2:]).clone() for k, v in batch.items()}
    batch["action"] = torch.rand(size, 8, 14, generator=gen)
    return batch


def corruptions(names, probability: float = 1.0, stats=STATS) -> BatchCorruptions:
    return BatchCorruptions(names, probability, KEYS, FEATURES, NORM_MAP, stats)


def raw_pixels(x):
    return x * STD + MEAN


def raw_mm(x):
    return (x + 1) / 2 * PAD_MAX_MM


def changed(before, after):
    """(T, ...) windows -> bool mask of the changed entries."""
    return before != after


def points_of(window):
    """(T, N, C) -> set of each frame's points, as tuples."""
    return [set(map(tuple, frame.tolist())) for frame in window]


def check_coarse_dropout(before, after):
    holes = (raw_pixels(after) - 0.5).abs().amax(dim=1) < 1e-5  # LeRobot's CoarseDropout fills mid-grey
    assert holes.any() and not holes.all()
    assert torch.allclose(after.permute(1, 0, 2, 3)[:, ~holes], before.permute(1, 0, 2, 3)[:, ~holes], atol=1e-5)


def check_gamma(before, after):
    gamma = raw_pixels(after).log() / raw_pixels(before).log()  # one gamma for every pixel of the window
    assert gamma.std() < 1e-3 and (gamma.mean() - 1).abs() > 1e-2


def check_changed_somewhere(before, after):
    assert changed(before, after).any()


def check_dropout(before, after):
    for kept, source in zip(points_of(after), points_of(before), strict=True):
        assert kept <= source and len(kept) < len(source)


def check_jitter(before, after):
    assert changed(before[..., :3], after[..., :3]).all()
    assert torch.equal(before[..., 3:], after[..., 3:])


def check_outliers(before, after):
    replaced = changed(before, after).any(dim=-1)  # (T, N) the points replaced
    assert torch.equal(replaced[0], replaced[1]) and replaced.any() and not replaced.all()
    assert after.abs().max() <= 1


def check_dead_pad(before, after):
    dead = (raw_mm(after).abs() < 1e-6).flatten(0, 2).all(dim=0)  # (pads,)
    assert dead.sum() == 1
    assert torch.allclose(after[..., ~dead], before[..., ~dead], atol=1e-6)


def check_tactile_noise(before, after):
    assert changed(before, after).all()


EFFECTS = {
    "rgb_coarse_dropout": check_coarse_dropout,
    "rgb_gamma": check_gamma,
    "rgb_affine": check_changed_somewhere,
    "rgb_noise": check_changed_somewhere,
    "pointcloud_dropout": check_dropout,
    "pointcloud_jitter": check_jitter,
    "pointcloud_outliers": check_outliers,
    "semantic_dropout": check_dropout,
    "semantic_jitter": check_jitter,
    "semantic_outliers": check_outliers,
    "tactile_dead_pad": check_dead_pad,
    "tactile_noise": check_tactile_noise,
}
"""What each corruption does to one sample's window (before, after), in the units of its definition."""
SAME_OVER_THE_WINDOW = ["rgb_coarse_dropout", "rgb_gamma", "rgb_affine", "pointcloud_dropout", "semantic_dropout",
                        "tactile_dead_pad"]
"""The corruptions without per-frame noise: identical frames in give identical frames out."""


def test_every_corruption_has_a_case():
    assert set(EFFECTS) == set(CORRUPTIONS)
    assert {c.modality for c in CORRUPTIONS.values()} == set(SENSOR_MODALITIES)


@pytest.mark.parametrize("name", list(CORRUPTIONS))
def test_a_corruption_changes_only_its_modality_the_way_it_names(name):
    modality = CORRUPTIONS[name].modality
    batch = batch_of(4)
    torch.manual_seed(0)
    corrupted, applied = corruptions([name])(batch)
    assert applied == [name] * 4
    for key, value in batch.items():
        if key in KEYS[modality]:
            assert corrupted[key].shape == value.shape and torch.isfinite(corrupted[key]).all()
            for sample in range(4):
                EFFECTS[name](value[sample], corrupted[key][sample])
        else:
            assert corrupted[key] is value, f"{name} touched {key}"
    assert not any(torch.equal(corrupted[k], batch[k]) for k in KEYS[modality])  # the caller's batch is intact
    assert all(torch.equal(a, b) for a, b in zip(batch.values(), batch_of(4).values(), strict=True))


@pytest.mark.parametrize("name", SAME_OVER_THE_WINDOW)
def test_a_corruption_is_the_same_over_a_samples_observation_window(name):
    torch.manual_seed(0)
    corrupted, _ = corruptions([name])(batch_of(4, same_frames=True))
    for key in KEYS[CORRUPTIONS[name].modality]:
        assert torch.equal(corrupted[key][:, 0], corrupted[key][:, 1])


def test_each_sample_gets_at_most_one_modality_corrupted_with_the_given_probability():
    size = 200
    batch = batch_of(size)
    torch.manual_seed(1)
    corrupted, applied = corruptions(list(CORRUPTIONS), probability=0.5)(batch)
    for sample, name in enumerate(applied):
        hit = [m for m, keys in KEYS.items() if any(not torch.equal(batch[k][sample], corrupted[k][sample])
                                                    for k in keys)]
        assert hit == ([] if name is None else [CORRUPTIONS[name].modality]), (sample, name)
    clean = applied.count(None)
    assert 60 < clean < 140
    assert set(applied) - {None} == set(CORRUPTIONS)


def test_corruptions_are_deterministic_by_seed():
    batch, corrupt = batch_of(32), corruptions(list(CORRUPTIONS), probability=0.7)

    def run(seed):
        torch.manual_seed(seed)
        return corrupt(batch)

    (first, applied), (again, applied_again), (other, applied_other) = run(3), run(3), run(4)
    assert applied == applied_again and all(torch.equal(first[k], again[k]) for k in batch)
    assert applied != applied_other or any(not torch.equal(first[k], other[k]) for k in batch)


# ------------------------------------------------------------------ through the policy
POLICY_CORRUPTIONS = ["rgb_gamma", "rgb_coarse_dropout", "pointcloud_outliers", "tactile_dead_pad"]
POLICY_STATS = {"observation.images.cam0": {"mean": MEAN, "std": STD},
                "observation.tactile": {"min": torch.zeros(4), "max": PAD_MAX_MM}}


def router_only_policy(**overrides) -> HemiDiffPolicy:
    """rgb, point-cloud and tactile experts, router-only training with corruptions on every sample."""
    torch.manual_seed(0)
    settings = dict(train_router_only=True, router_corruptions=POLICY_CORRUPTIONS, router_corruption_prob=1.0,
                    router_modality_dropout=0.0)
    return HemiDiffPolicy(tiny_config(**{**settings, **overrides}), dataset_stats=POLICY_STATS)


def seeded(policy, batch, seed=0):
    torch.manual_seed(seed)
    return policy.compute_losses(batch)[0]["router"]


def test_evaluation_mode_never_corrupts():
    corrupting = router_only_policy()
    clean = router_only_policy(router_corruptions=[])
    clean.load_state_dict(corrupting.state_dict())
    batch = random_batch(corrupting.config, batch_size=4)
    corrupting.eval(), clean.eval()
    assert torch.equal(seeded(corrupting, batch), seeded(clean, batch))
    obs = {k: v for k, v in batch.items() if not k.startswith("action")}
    noise = torch.randn(4, corrupting.config.horizon, 14)
    assert torch.equal(corrupting.predict_action_chunk(obs, noise=noise), clean.predict_action_chunk(obs, noise=noise))
    corrupting.train(), clean.train()
    assert not torch.equal(seeded(corrupting, batch), seeded(clean, batch))  # guard: training does corrupt


def test_router_only_training_with_corruptions_leaves_every_expert_bitwise_unchanged():
    policy = router_only_policy().train()
    with torch.no_grad():  # EMA experts differ from the raw ones (as in any checkpoint after training)
        for p in policy.ema_model.experts.parameters():
            p.add_(0.01)
    experts = {k: v.clone() for k, v in policy.model.experts.state_dict().items()}
    ema_experts = {k: v.clone() for k, v in policy.ema_model.experts.state_dict().items()}
    router = {k: v.clone() for k, v in policy.model.router.state_dict().items()}
    ema_router = {k: v.clone() for k, v in policy.ema_model.router.state_dict().items()}
    optimizer = torch.optim.AdamW(policy.get_optim_params(), lr=1e-2)
    for seed in range(2):
        loss, info = policy.forward(random_batch(policy.config, batch_size=4, seed=seed))
        loss.backward()
        optimizer.step()
        optimizer.zero_grad()
        policy.update()
    assert set(info) >= {"loss_router"} and not any(f"loss_{n}" in info for n in policy.expert_names)
    for before, module in ((experts, policy.model.experts), (ema_experts, policy.ema_model.experts)):
        after = module.state_dict()
        assert all(torch.equal(before[k], after[k]) for k in before)
    for before, module in ((router, policy.model.router), (ema_router, policy.ema_model.router)):
        after = module.state_dict()
        assert not all(torch.equal(before[k], after[k]) for k in before)


def test_a_saved_policy_corrupts_alike_with_the_datasets_statistics_and_evaluates_without_them(tmp_path):
    policy = router_only_policy()
    policy.save_pretrained(tmp_path)
    with_stats = HemiDiffPolicy.from_pretrained(tmp_path, dataset_stats=POLICY_STATS)
    without = HemiDiffPolicy.from_pretrained(tmp_path)
    batch = random_batch(policy.config, batch_size=4)
    policy.train(), with_stats.train()
    assert torch.equal(seeded(policy, batch), seeded(with_stats, batch))
    obs = {k: v for k, v in batch.items() if not k.startswith("action")}
    noise = torch.randn(4, policy.config.horizon, 14)
    assert torch.equal(policy.eval().predict_action_chunk(obs, noise=noise),
                       without.eval().predict_action_chunk(obs, noise=noise))


def error_of(build) -> str:
    with pytest.raises(ValueError) as info:
        build()
    return str(info.value)


def test_an_unknown_corruption_is_refused_naming_every_allowed_name():
    message = error_of(lambda: tiny_config(router_corruptions=["rgb_blur"]))
    assert "`router_corruptions`" in message and "'rgb_blur'" in message, message
    assert all(repr(name) in message for name in CORRUPTIONS), message


def test_a_corruption_of_a_modality_no_expert_reads_is_refused_naming_the_allowed_ones():
    message = error_of(lambda: router_only_policy(router_corruptions=["tactile_noise", "semantic_jitter"]))
    assert "`router_corruptions`" in message and "['semantic_jitter']" in message, message
    allowed = [n for n, c in CORRUPTIONS.items() if c.modality in ("rgb", "pointcloud", "tactile")]
    assert f"allowed here: {allowed}" in message, message


def test_corruptions_without_router_only_training_are_refused_naming_the_flag():
    message = error_of(lambda: router_only_policy(train_router_only=False))
    assert "`router_corruptions`" in message and "--policy.train_router_only=true" in message, message


def test_a_raw_unit_corruption_without_statistics_is_refused_when_it_first_applies():
    torch.manual_seed(0)
    policy = HemiDiffPolicy(tiny_config(train_router_only=True, router_corruptions=["tactile_dead_pad"],
                                        router_corruption_prob=1.0))  # built without dataset_stats
    batch = random_batch(policy.config, batch_size=2)
    policy.eval().compute_losses(batch)  # evaluation needs no statistics
    message = error_of(lambda: policy.train().compute_losses(batch))
    assert "'tactile_dead_pad'" in message and "'observation.tactile'" in message and "dataset_stats" in message
