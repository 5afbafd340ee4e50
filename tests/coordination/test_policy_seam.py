"""The guidance through the policy's sampler seam (`HemiDiffPolicy.guide_factory`), under inference mode."""

import numpy as np
import torch
from gym_bimanual.robot import HOME_QPOS
from helpers import (  # tests/policy/helpers.py (on the path via tests/conftest.py)
    input_features,
    random_batch,
    tiny_config,
)

from lerobot_hemidiff.coordination import CoordinationGuidance, DemonstrationReference
from lerobot_hemidiff.modeling_hemidiff import HemiDiffPolicy


def _guidance(coordination_lambda: float) -> CoordinationGuidance:
    rng = np.random.default_rng(0)
    t = np.linspace(0, 1, 20)[:, None]
    base = HOME_QPOS + 0.3 * np.sin(2 * np.pi * t + rng.uniform(0, 6, 14))
    demos = [(base + 0.02 * rng.normal(size=base.shape)).astype(np.float32) for _ in range(3)]
    stacked = np.concatenate(demos)
    guidance = CoordinationGuidance.build(
        action_stats={"min": stacked.min(0), "max": stacked.max(0)}, coordination_lambda=coordination_lambda
    )
    guidance.reference = DemonstrationReference.from_episodes(guidance.energy.kinematics, demos)
    return guidance


def test_policy_sampler_seam_with_coordination_guidance():
    torch.manual_seed(0)
    config = tiny_config(input_features=input_features(images=0, pointcloud=False, tactile=True))
    policy = HemiDiffPolicy(config).eval()
    batch = random_batch(config, batch_size=2, with_action=False)
    noise = torch.randn(2, config.horizon, 14, generator=torch.Generator().manual_seed(1))
    start = config.n_obs_steps - 1
    guides = []

    def factory(guidance):
        def make(policy, batch):
            guides.append(
                guidance.chunk_guide(
                    policy.noise_scheduler, config.horizon, current_step=torch.zeros(2), current_action_index=start
                )
            )
            return guides[-1]

        return make

    off, on = _guidance(0.0), _guidance(1.0)  # built outside inference mode, as a policy's modules are
    with torch.inference_mode():
        unguided = policy.predict_action_chunk(batch, noise=noise)
        policy.guide_factory = factory(off)
        assert torch.equal(policy.predict_action_chunk(batch, noise=noise), unguided)
        policy.guide_factory = factory(on)
        guided = policy.predict_action_chunk(batch, noise=noise)
    guide = guides[-1]
    assert len(guide.history) == config.num_train_timesteps
    window = slice(start, start + config.n_action_steps)
    refs = guide.ref_translation[:, window], guide.ref_rotation[:, window]
    energy = guide.energy_fn
    assert energy(guided, *refs).sum() < energy(unguided, *refs).sum()
