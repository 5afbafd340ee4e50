"""The point-cloud input stage: workspace crop and farthest-point sampling in metres, channel choice, augmentation."""

import re

import pytest
import torch
from gym_bimanual.sensors.pointcloud import farthest_point_sample as env_farthest_point_sample

from lerobot_hemidiff.encoders import PointCloudEncoder, PointSampler
from lerobot_hemidiff.encoders.point_sampling import farthest_point_sample

BOX = ((-0.2, -0.5, -0.5), (0.3, 0.5, 1.0))
SCALE = torch.tensor([0.5, 1.0, 2.0])
OFFSET = torch.tensor([0.1, 0.0, -0.2])
"""The processor's normalisation in these tests: xyz in metres = normalised xyz * SCALE + OFFSET."""


def sampler(**kwargs) -> PointSampler:
    sampler = PointSampler(6, **kwargs).eval()
    sampler.set_xyz_to_metres(SCALE, OFFSET)
    return sampler


def clouds(batch: int = 3, points: int = 200, seed: int = 0) -> torch.Tensor:
    """Normalised clouds (batch, points, 6): xyz spread well beyond BOX, colour in [-1, 1]."""
    return torch.rand(batch, points, 6, generator=torch.Generator().manual_seed(seed)) * 2 - 1


def metres(points: torch.Tensor) -> torch.Tensor:
    return points[..., :3] * SCALE + OFFSET


def box_metres(out: torch.Tensor) -> torch.Tensor:
    """A sampler's output xyz (mapped from BOX to [-1, 1]) back in metres."""
    low, high = torch.tensor(BOX)
    return (out[..., :3] + 1) / 2 * (high - low) + low


def rows(points: torch.Tensor) -> set[tuple[float, ...]]:
    return {tuple(round(v, 4) for v in row) for row in points.tolist()}


def test_crop_keeps_exactly_the_points_inside_the_box_in_metres():
    x = clouds()
    out = sampler(workspace_box=BOX)(x)
    assert out.shape == x.shape
    low, high = torch.tensor(BOX)
    for b in range(len(x)):
        inside = ((metres(x[b]) >= low) & (metres(x[b]) <= high)).all(dim=1)
        assert 0 < int(inside.sum()) < len(x[b])
        kept = torch.cat([box_metres(out[b]), out[b, :, 3:]], dim=1)
        assert rows(kept) == rows(torch.cat([metres(x[b])[inside], x[b, inside, 3:]], dim=1))
        assert bool(((out[b, :, :3] >= -1) & (out[b, :, :3] <= 1)).all())


def test_fps_matches_the_gym_bimanual_reference_sampler():
    # With at most 8 candidates per output point the env's sampler skips its voxel thinning: exact FPS, the same
    # first point (the farthest from the centroid).
    xyz = torch.rand(2, 120, 3, generator=torch.Generator().manual_seed(1))
    chosen, distinct = farthest_point_sample(xyz, torch.ones(2, 120, dtype=torch.bool), 20)
    for b in range(2):
        assert chosen[b].tolist() == env_farthest_point_sample(xyz[b].numpy(), 20).tolist()
    assert distinct.tolist() == [20, 20]


def test_fps_gives_num_points_distinct_in_box_points_deterministically():
    x = clouds(points=800)
    s = sampler(workspace_box=BOX, num_points=16)
    out = s(x)
    assert out.shape == (3, 16, 6)
    assert torch.equal(out, s(x))
    for b in range(3):
        assert len(rows(out[b])) == 16
        assert bool(((out[b, :, :3] >= -1) & (out[b, :, :3] <= 1)).all())


def test_fps_of_an_already_sampled_cloud_keeps_its_points():
    x = clouds()
    once = sampler(num_points=32)(x)
    again = sampler(num_points=32)(once)
    chosen, distinct = farthest_point_sample(metres(once), torch.ones(3, 32, dtype=torch.bool), 32)
    assert distinct.tolist() == [32, 32, 32]
    for b in range(3):
        assert rows(again[b]) == rows(once[b])
        assert sorted(chosen[b].tolist()) == list(range(32))


def test_output_does_not_depend_on_the_order_of_the_points():
    x = clouds()
    s = sampler(workspace_box=BOX, num_points=16)
    shuffled = x[:, torch.randperm(x.shape[1])]
    assert torch.equal(s(shuffled), s(x))


def test_too_few_points_in_the_box_are_repeated_and_pool_to_their_own_feature():
    x = clouds(batch=1, points=40)
    inside = torch.tensor([[0.0, 0.1, 0.1], [0.1, 0.2, 0.2], [0.2, 0.3, 0.3], [-0.1, 0.0, 0.4], [0.0, 0.0, 0.0]])
    x[0, :, 2] = 0.9  # every point 1.6 m high, above the box
    x[0, 10:15, :3] = (inside - OFFSET) / SCALE
    x[0, 30] = x[0, 12]  # a copy is not a new point
    s = sampler(workspace_box=BOX, num_points=16)
    out = s(x)
    assert len(rows(out[0])) == 5
    assert torch.equal(out[0, 5:], out[0, torch.arange(5, 16) % 5])
    encoder = PointCloudEncoder(6, sampler=s).eval()
    alone = encoder.projection(encoder.point_mlp(out[:, :5]).amax(dim=1))
    torch.testing.assert_close(encoder(x), alone)


def test_a_cloud_without_a_point_in_the_box_is_zeros_and_has_no_points():
    x = clouds()
    x[1, :, 2] = 0.9
    s = sampler(workspace_box=BOX, num_points=16)
    out = s(x)
    assert torch.equal(out[1], torch.zeros(16, 6))
    assert s.has_points(x).tolist() == [True, False, True]
    assert s.has_points(x.view(1, 3, 200, 6)).tolist() == [[True, False, True]]
    assert torch.isfinite(PointCloudEncoder(6, sampler=s)(x)).all()


def test_xyz_only_or_every_channel():
    x = clouds()
    xyz = sampler(workspace_box=BOX, num_points=16, xyz_only=True)(x)
    every = sampler(workspace_box=BOX, num_points=16)(x)
    assert xyz.shape == (3, 16, 3)
    assert torch.equal(xyz, every[..., :3])
    assert rows(every[0, :, 3:]) <= rows(x[0, :, 3:])  # the colour as the processor normalised it
    assert torch.equal(PointSampler(6, xyz_only=True)(x), x[..., :3])
    assert torch.equal(PointSampler(6)(x), x)


def test_without_a_crop_the_sampled_points_keep_the_processors_units():
    x = clouds(points=50)
    s = PointSampler(6, num_points=10).eval()
    per_point_scale = SCALE * torch.linspace(1, 2, 50)[:, None]  # statistics per point index
    s_points = PointSampler(6, num_points=10, points=50).eval()
    s.set_xyz_to_metres(SCALE, OFFSET)
    s_points.set_xyz_to_metres(per_point_scale, OFFSET)
    for module in (s, s_points):
        out = module(x)
        for b in range(3):
            assert rows(out[b]) <= rows(x[b])


def test_augmentation_only_in_training():
    x = clouds(batch=4)
    plain = sampler(workspace_box=BOX, num_points=16)
    augmented = sampler(workspace_box=BOX, num_points=16, jitter_std=0.01, translation=0.05, dropout=0.3, window=2)
    assert torch.equal(augmented(x), plain(x))
    augmented.train()
    first, second = augmented(x), augmented(x)
    assert not torch.equal(first, plain(x)) and not torch.equal(first, second)
    assert not torch.equal(sampler(workspace_box=BOX, num_points=16, dropout=0.3).train()(x), plain(x))


def test_translation_moves_a_samples_whole_window_by_one_bounded_shift():
    x = clouds(batch=4)
    plain = sampler(workspace_box=BOX, num_points=16)
    shifted = sampler(workspace_box=BOX, num_points=16, translation=0.05, window=2).train()
    shift = box_metres(shifted(x)) - box_metres(plain(x))  # (4 clouds = 2 samples x 2 steps, 16, 3)
    torch.testing.assert_close(shift, shift[:, :1].expand_as(shift))
    torch.testing.assert_close(shift[0], shift[1])
    torch.testing.assert_close(shift[2], shift[3])
    assert not torch.allclose(shift[0], shift[2])
    assert float(shift.abs().max()) <= 0.05 + 1e-6
    with pytest.raises(ValueError, match="3 clouds are not whole windows of 2 observation steps"):
        shifted(x[:3])


def test_jitter_has_the_asked_spread_in_metres():
    x = clouds(batch=8, points=400)
    plain = sampler(num_points=256)
    jittered = sampler(num_points=256, jitter_std=0.01).train()
    noise = (jittered(x) - plain(x))[..., :3] * SCALE
    assert abs(float(noise.std()) - 0.01) < 0.001


def test_dropout_never_empties_a_cloud():
    x = clouds(batch=1)
    x[0, :, 2] = 0.9
    x[0, 7, :3] = (torch.tensor([0.0, 0.1, 0.2]) - OFFSET) / SCALE
    out = sampler(workspace_box=BOX, num_points=8, dropout=0.95).train()(x)
    assert len(rows(out[0])) == 1
    torch.testing.assert_close(box_metres(out[0, 0]), torch.tensor([0.0, 0.1, 0.2]))


def test_a_metric_sampler_without_statistics_names_the_key_and_the_fix():
    s = PointSampler(6, workspace_box=BOX, name="observation.pointcloud")
    with pytest.raises(ValueError, match=re.escape("'observation.pointcloud': the expert crops, farthest-point samples "
                                                   "or augments this point cloud in the dataset's units, but")):
        s(clouds())
    with pytest.raises(ValueError, match="scale every axis by > 0"):
        s.set_xyz_to_metres(torch.tensor([1.0, 0.0, 1.0]), OFFSET)
