"""Coordination guidance: sign, full DDPM/DDIM sampling, lambda = 0 exactness, last-k, clipping, steps, errors."""

import numpy as np
import pytest
import torch
from coordination_helpers import write_lerobot_dataset
from diffusers import DDIMScheduler, DDPMScheduler, DPMSolverMultistepScheduler
from gym_bimanual.robot import HOME_QPOS

from lerobot_hemidiff.coordination import (
    CoordinationEnergy,
    CoordinationGuidance,
    DemonstrationReference,
    RobotDescriptionMismatchError,
)

HORIZON, BATCH = 8, 4


def _scheduler(kind="DDPM", prediction_type="epsilon"):
    schedule = dict(num_train_timesteps=100, beta_schedule="squaredcos_cap_v2", prediction_type=prediction_type)
    if kind == "DPMSolver":
        return DPMSolverMultistepScheduler(**schedule, thresholding=True, dynamic_thresholding_ratio=1.0)
    cls = DDPMScheduler if kind == "DDPM" else DDIMScheduler
    return cls(**schedule, clip_sample=True)


def _sample(scheduler, noise, steps, guide=None, seed=0):
    """The reverse loop with the sampler's guidance seam, for a zero-noise-prediction model."""
    generator = torch.Generator().manual_seed(seed)
    scheduler.set_timesteps(steps)
    x = noise
    for t in scheduler.timesteps:
        eps = torch.zeros_like(x)
        if guide is not None:
            eps = guide(x, eps, t)
        x = scheduler.step(eps, t, x, generator=generator).prev_sample
    return x


@pytest.fixture(scope="module")
def demonstrations():
    """Five 30-step demos around the robot's home pose with smooth per-episode joint offsets."""
    rng = np.random.default_rng(0)
    time = np.linspace(0, 1, 30)[:, None]
    return [
        (HOME_QPOS + 0.3 * np.sin(2 * np.pi * time + rng.uniform(0, 6, 14)) * rng.uniform(0.2, 1, 14)).astype(np.float32)
        for _ in range(5)
    ]


def _guidance(robot_kinematics, demonstrations, **kwargs):
    stacked = np.concatenate(demonstrations)
    energy = CoordinationEnergy(robot_kinematics, torch.from_numpy(stacked.min(0)), torch.from_numpy(stacked.max(0)))
    reference = DemonstrationReference.from_episodes(robot_kinematics, demonstrations, window=5)
    return CoordinationGuidance(energy, reference, **kwargs)


def _noise(seed=1):
    return torch.randn(BATCH, HORIZON, 14, generator=torch.Generator().manual_seed(seed))


def test_one_guided_step_lowers_the_energy(robot_kinematics, demonstrations):
    guidance = _guidance(robot_kinematics, demonstrations, coordination_lambda=1.0)
    scheduler = _scheduler()
    scheduler.set_timesteps(100)
    x = torch.rand(BATCH, HORIZON, 14, generator=torch.Generator().manual_seed(2)) * 2 - 1
    guide = guidance.chunk_guide(scheduler, HORIZON, current_step=torch.tensor([0, 5, 10, 20]))
    for t in (scheduler.timesteps[-1], scheduler.timesteps[-10], scheduler.timesteps[-40]):
        eps = torch.zeros_like(x)
        plain = scheduler.step(eps, t, x, generator=torch.Generator().manual_seed(3)).prev_sample
        guided = scheduler.step(guide(x, eps, t), t, x, generator=torch.Generator().manual_seed(3)).prev_sample
        assert (guide.energy(guided) < guide.energy(plain)).all(), int(t)


@pytest.mark.parametrize(("kind", "steps"), [("DDPM", 100), ("DDIM", 10), ("DPMSolver", 10)])
def test_guided_sampling_ends_with_lower_energy_than_unguided(robot_kinematics, demonstrations, kind, steps):
    guidance = _guidance(robot_kinematics, demonstrations, coordination_lambda=1.0)
    guide = guidance.chunk_guide(_scheduler(kind), HORIZON, current_step=torch.tensor([0, 7, 14, 40]))
    unguided = _sample(_scheduler(kind), _noise(), steps)
    guided = _sample(guide.scheduler, _noise(), steps, guide)
    before, after = guide.energy(unguided), guide.energy(guided)
    assert (after < before).all() and after.sum() < 0.7 * before.sum(), (before, after)
    assert len(guide.history) == steps
    assert guide.history[0].energy.shape == (BATCH,) and guide.history[0].timestep == int(guide.scheduler.timesteps[0])


def test_guidance_works_under_inference_mode(robot_kinematics, demonstrations):
    """lerobot-eval samples under torch.inference_mode(); the guide still takes its FK gradient."""
    guidance = _guidance(robot_kinematics, demonstrations)
    with torch.inference_mode():
        guide = guidance.chunk_guide(_scheduler(), HORIZON, current_step=torch.tensor([0, 7, 14, 40]))
        guided = _sample(guide.scheduler, _noise(), 100, guide)
        unguided = _sample(_scheduler(), _noise(), 100)
        assert (guide.energy(guided) < guide.energy(unguided)).all()


def test_lambda_zero_is_exactly_unguided(robot_kinematics, demonstrations):
    guidance = _guidance(robot_kinematics, demonstrations, coordination_lambda=0.0)
    scheduler = _scheduler()
    guide = guidance.chunk_guide(scheduler, HORIZON, current_step=torch.zeros(BATCH))
    eps = torch.randn(BATCH, HORIZON, 14)
    assert guide(torch.randn(BATCH, HORIZON, 14), eps, torch.tensor(5)) is eps
    assert torch.equal(_sample(_scheduler(), _noise(), 100), _sample(scheduler, _noise(), 100, guide))
    assert guide.history == []


def test_last_k_steps_guides_only_the_least_noisy_steps(robot_kinematics, demonstrations):
    guidance = _guidance(robot_kinematics, demonstrations, last_k_steps=3)
    scheduler = _scheduler("DDIM")
    guide = guidance.chunk_guide(scheduler, HORIZON, current_step=torch.zeros(BATCH))  # before set_timesteps
    _sample(scheduler, _noise(), 10, guide)
    assert [r.timestep for r in guide.history] == [int(t) for t in scheduler.timesteps[-3:]]


def test_gradient_clipping_bounds_the_added_noise(robot_kinematics, demonstrations):
    clip = 0.05
    guidance = _guidance(robot_kinematics, demonstrations, coordination_lambda=2.0, grad_clip_norm=clip)
    scheduler = _scheduler()
    scheduler.set_timesteps(100)
    guide = guidance.chunk_guide(scheduler, HORIZON, current_step=torch.zeros(BATCH))
    t = scheduler.timesteps[50]
    eps = torch.zeros(BATCH, HORIZON, 14)
    added = guide(_noise().clamp(-1, 1), eps, t)
    scale = float((1 - scheduler.alphas_cumprod[int(t)]).sqrt())
    assert (guide.history[0].grad_norm > clip).all()
    torch.testing.assert_close(added.flatten(1).norm(dim=-1), torch.full((BATCH,), 2.0 * scale * clip), rtol=1e-4, atol=0)


def test_gradient_goes_through_fk_only(robot_kinematics, demonstrations):
    guidance = _guidance(robot_kinematics, demonstrations)
    scheduler = _scheduler()
    scheduler.set_timesteps(100)
    guide = guidance.chunk_guide(scheduler, HORIZON, current_step=torch.zeros(BATCH))
    weight = torch.tensor(0.5, requires_grad=True)
    sample = _noise() * weight  # part of a graph, as if produced by a network
    out = guide(sample, torch.zeros(BATCH, HORIZON, 14), scheduler.timesteps[-1])
    assert not out.requires_grad and weight.grad is None
    assert out[..., [6, 13]].abs().max() == 0  # grippers are outside FK: no coordination gradient


def test_chunk_steps_in_time_and_proprio_modes(robot_kinematics, demonstrations):
    time_mode = _guidance(robot_kinematics, demonstrations)
    steps = time_mode.chunk_steps(4, current_step=torch.tensor([0, 10]), current_action_index=1)
    assert steps.tolist() == [[-1, 0, 1, 2], [9, 10, 11, 12]]
    proprio_mode = _guidance(robot_kinematics, demonstrations, mode="proprio")
    mean = proprio_mode.reference.proprio
    steps = proprio_mode.chunk_steps(3, proprio=mean[[4, 25]] + 1e-4)
    assert steps.tolist() == [[4, 5, 6], [25, 26, 27]]
    guide = proprio_mode.chunk_guide(_scheduler(), 3, proprio=mean[[4, 25]])
    torch.testing.assert_close(guide.ref_translation, proprio_mode.reference.translation[torch.tensor([[4, 5, 6], [25, 26, 27]])])


def test_bad_guidance_settings_are_named(robot_kinematics, demonstrations):
    guidance = _guidance(robot_kinematics, demonstrations)
    with pytest.raises(ValueError, match="needs current_step"):
        guidance.chunk_guide(_scheduler(), HORIZON)
    with pytest.raises(ValueError, match="needs the current proprioception"):
        _guidance(robot_kinematics, demonstrations, mode="proprio").chunk_guide(_scheduler(), HORIZON)
    with pytest.raises(ValueError, match="epsilon or sample prediction; the scheduler predicts 'v_prediction'"):
        guidance.chunk_guide(_scheduler(prediction_type="v_prediction"), HORIZON, current_step=torch.zeros(1))
    for kwargs, message in (
        ({"mode": "phase"}, "coordination_mode must be one of"),
        ({"coordination_lambda": -1.0}, "coordination_lambda must be >= 0"),
        ({"grad_clip_norm": 0.0}, "grad clip must be > 0"),
        ({"last_k_steps": 0}, "last_k_steps must be >= 1"),
    ):
        with pytest.raises(ValueError, match=message):
            _guidance(robot_kinematics, demonstrations, **kwargs)
    guide = guidance.chunk_guide(_scheduler(), HORIZON, current_step=torch.zeros(2))
    with pytest.raises(ValueError, match="does not match the guide's chunk"):
        guide(torch.zeros(BATCH, HORIZON, 14), torch.zeros(BATCH, HORIZON, 14), 3)


def test_build_from_a_dataset_and_reload_from_its_state_dict(tmp_path, demonstrations, cartesian_kinematics):
    write_lerobot_dataset(tmp_path / "ds", demonstrations, demonstrations)
    stacked = np.concatenate(demonstrations)
    stats = {"min": stacked.min(0), "max": stacked.max(0)}
    trained = CoordinationGuidance.build(dataset=tmp_path / "ds", action_stats=stats, state_stats=stats, mode="proprio")
    assert len(trained.reference) == 30
    # proprio mode on normalised states: the demos' mean normalised state at step 12 matches step 12
    low, high = torch.from_numpy(stats["min"]), torch.from_numpy(stats["max"])
    normalised = (2 * (torch.from_numpy(np.stack(demonstrations)[:, 12]) - low) / (high - low) - 1).mean(0)
    assert int(trained.reference.match_phase(normalised[None])[0]) == 12

    loaded = CoordinationGuidance.build(mode="proprio")  # the from_pretrained path: no dataset, no stats
    loaded.load_state_dict(trained.state_dict())
    for key, value in trained.state_dict().items():
        assert torch.equal(loaded.state_dict()[key], value), key
    scheduler = _scheduler()
    x = _noise()
    a = trained.chunk_guide(scheduler, HORIZON, proprio=normalised.expand(BATCH, 14)).energy(x)
    b = loaded.chunk_guide(scheduler, HORIZON, proprio=normalised.expand(BATCH, 14)).energy(x)
    assert torch.equal(a, b)

    other = CoordinationGuidance(CoordinationEnergy(cartesian_kinematics, None, None), DemonstrationReference())
    with pytest.raises(RobotDescriptionMismatchError, match="point `robot_description` at the robot"):
        other.load_state_dict(trained.state_dict())


@pytest.mark.parametrize("kind", ["DDPM", "DDIM"])
def test_sample_prediction_is_guided_to_the_same_step_as_epsilon_prediction(robot_kinematics, demonstrations, kind):
    """A model predicting x0 and one predicting the equivalent eps take the same guided reverse step."""
    guidance = _guidance(robot_kinematics, demonstrations, coordination_lambda=1.0)
    steps = []
    for prediction in ("epsilon", "sample"):
        scheduler = _scheduler(kind, prediction_type=prediction)
        scheduler.config.clip_sample = False  # clipping x0 would make the two parametrisations differ
        scheduler.set_timesteps(10 if kind == "DDIM" else 100)
        guide = guidance.chunk_guide(scheduler, HORIZON, current_step=torch.tensor([0, 7, 14, 40]))
        t = scheduler.timesteps[-3]
        x, eps = _noise(2).clamp(-1, 1), 0.1 * _noise(3)
        alphabar = scheduler.alphas_cumprod[int(t)]
        output = eps if prediction == "epsilon" else (x - (1 - alphabar).sqrt() * eps) / alphabar.sqrt()
        guided = guide(x, output, t)
        assert not torch.equal(guided, output)
        steps.append(scheduler.step(guided, t, x, generator=torch.Generator().manual_seed(0)).prev_sample)
    torch.testing.assert_close(steps[1], steps[0], atol=1e-5, rtol=0)
