"""hemidiff-compose: separately trained experts compose exactly, mismatches name the field, router-only training on
the composed checkpoint through lerobot-train leaves every expert bitwise unchanged."""

import json
import os
import shutil
import sys
from pathlib import Path

import bounded
import pytest
import torch
from helpers import random_batch, tiny_config
from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata
from lerobot.policies.factory import make_pre_post_processors
from lerobot.utils.constants import IMAGENET_STATS
from lerobot.utils.feature_utils import dataset_to_policy_features
from safetensors.torch import load_file
from tiny_dataset import write_tiny_dataset

from lerobot_hemidiff.cli.compose import main
from lerobot_hemidiff.modeling_hemidiff import HemiDiffPolicy
from lerobot_hemidiff.processor_hemidiff import make_hemidiff_pre_post_processors
from lerobot_hemidiff.workflows.compose import compose

BIN = Path(sys.executable).parent
ENV = {**os.environ, "HF_HUB_OFFLINE": "1", "WANDB_MODE": "disabled"}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = write_tiny_dataset(tmp_path_factory.mktemp("compose") / "data")
    meta = LeRobotDatasetMetadata("local/tiny", root=root)
    features = {k: f for k, f in dataset_to_policy_features(meta.features).items() if k != "action"}
    return root, features, lerobot_train_stats(meta)


def lerobot_train_stats(meta: LeRobotDatasetMetadata) -> dict:
    """The statistics lerobot-train normalises with: the dataset's, ImageNet's for cameras (its default)."""
    stats = {k: dict(v) for k, v in meta.stats.items()}
    for key in meta.camera_keys:
        stats[key].update({name: torch.tensor(value, dtype=torch.float32) for name, value in IMAGENET_STATS.items()})
    return stats


def make_expert(path: Path, dataset, modality: str, seed: int, stats=None, **overrides) -> HemiDiffPolicy:
    """A single-expert checkpoint whose EMA copy differs from its raw weights, saved as a pretrained_model dir."""
    _, features, dataset_stats = dataset
    torch.manual_seed(seed)
    policy = HemiDiffPolicy(tiny_config(input_features=features, train_experts=[modality], **overrides))
    with torch.no_grad():
        for p in policy.model.parameters():
            p.add_(0.05 * torch.randn_like(p))
        policy.update()  # EMA <- weights
        for p in policy.model.parameters():
            p.add_(0.05 * torch.randn_like(p))  # raw weights now differ from the EMA copy used for sampling
    policy.save_pretrained(path)
    for pipeline in make_hemidiff_pre_post_processors(policy.config, stats or dataset_stats):
        pipeline.save_pretrained(path)
    return policy.eval()


@pytest.fixture(scope="module")
def experts(dataset, tmp_path_factory):
    base = tmp_path_factory.mktemp("experts")
    rgb = make_expert(base / "rgb", dataset, "rgb", seed=1)
    tactile = make_expert(base / "tactile", dataset, "tactile", seed=2)
    return {"rgb": (rgb, base / "rgb"), "tactile": (tactile, base / "tactile")}


def sources(experts, **names):
    return [(new, experts[old][1]) for new, old in names.items()]


def test_fixed_weights_compose_to_the_weighted_sum_of_the_experts_noise(experts, tmp_path):
    left, right = [0.25, 0.75], [0.6, 0.4]
    out = compose(sources(experts, vision="rgb", touch="tactile"), tmp_path / "c", "fixed", left + right)
    composed = HemiDiffPolicy.from_pretrained(out).eval()
    assert [(s.name, s.modality) for s in composed.config.experts] == [("vision", "rgb"), ("touch", "tactile")]
    assert set(composed.config.input_features) == {
        "observation.state", "observation.images.top", "observation.tactile"}

    batch = random_batch(composed.config, with_action=False, seed=3)
    noisy = torch.randn(3, composed.config.horizon, 14, generator=torch.Generator().manual_seed(4))
    timesteps = torch.tensor([0, 4, 9])
    with torch.no_grad():
        conds, available = composed.ema_model.encode(batch)
        weights = composed.ema_model.router(conds, available)
        eps = composed.ema_model.composed_noise(noisy, timesteps, conds, weights)
        single = []
        for name in ("rgb", "tactile"):
            model = experts[name][0].ema_model
            single.append(model.expert_noise(noisy, timesteps, model.encode(batch)[0])[0])
    expected = torch.cat([left[0] * single[0][..., :7] + left[1] * single[1][..., :7],
                          right[0] * single[0][..., 7:] + right[1] * single[1][..., 7:]], dim=-1)
    assert torch.allclose(eps, expected, atol=1e-6, rtol=1e-5)
    assert not torch.allclose(single[0], single[1], atol=1e-3)  # the check compares two different experts


def test_composed_checkpoint_loads_with_lerobot_and_weight_one_reproduces_an_expert(experts, dataset, tmp_path):
    out = compose(sources(experts, rgb="rgb", tactile="tactile"), tmp_path / "c", "fixed", [1.0, 0.0])
    composed = HemiDiffPolicy.from_pretrained(out).eval()
    rgb = experts["rgb"][0]
    batch = random_batch(composed.config, with_action=False, seed=5)
    noise = torch.randn(3, composed.config.horizon, 14, generator=torch.Generator().manual_seed(6))
    assert torch.allclose(composed.predict_action_chunk(batch, noise=noise), rgb.predict_action_chunk(batch, noise=noise),
                          atol=1e-5)

    pre, post = make_pre_post_processors(composed.config, pretrained_path=str(out))
    normaliser = next(s for s in pre.steps if type(s).__name__ == "NormalizerProcessorStep")
    unnormaliser = next(s for s in post.steps if type(s).__name__ == "UnnormalizerProcessorStep")
    source_pre, _ = make_pre_post_processors(rgb.config, pretrained_path=str(experts["rgb"][1]))
    source_stats = next(s for s in source_pre.steps if type(s).__name__ == "NormalizerProcessorStep").state_dict()
    saved = normaliser.state_dict()
    assert {k.rsplit(".", 1)[0] for k in saved} == {"observation.state", "observation.images.top",
                                                     "observation.tactile", "action"}
    assert all(torch.equal(saved[k], source_stats[k]) for k in saved if k in source_stats)
    assert torch.equal(unnormaliser.state_dict()["action.max"], source_stats["action.max"])
    observation = {"observation.state": torch.zeros(1, 14), "observation.images.top": torch.rand(1, 3, 64, 64),
                   "observation.tactile": torch.rand(1, 16, 16, 4)}
    action = post(composed.select_action(pre(observation)))
    assert action.shape == (1, 14) and torch.isfinite(action).all()


def test_asymmetric_router_is_fresh_and_experts_keep_their_sampling_weights(experts, tmp_path):
    out = compose(sources(experts, rgb="rgb", tactile="tactile"), tmp_path / "c")
    state = load_file(out / "model.safetensors")
    for i, name in enumerate(("rgb", "tactile")):
        source = load_file(experts[name][1] / "model.safetensors")
        ema = {k[len("ema_model.experts.0."):]: v for k, v in source.items() if k.startswith("ema_model.experts.0.")}
        for copy_name in ("model", "ema_model"):
            assert all(torch.equal(state[f"{copy_name}.experts.{i}.{k}"], v) for k, v in ema.items())
    assert any(k.startswith("model.router.net.") for k in state) and int(state["ema_updates"]) == 0
    assert json.loads((out / "config.json").read_text())["router_mode"] == "asymmetric"


@pytest.mark.parametrize(
    ("overrides", "stats_change", "message"),
    [
        ({"horizon": 16}, None, "experts 'rgb' and 'tactile' differ in horizon: 8 vs 16"),
        ({"num_train_timesteps": 20}, None, "differ in num_train_timesteps: 10 vs 20"),
        ({"left_arm_dims": list(range(7, 14)), "right_arm_dims": list(range(7)),
          "left_arm_joint_dims": list(range(7, 13)), "right_arm_joint_dims": list(range(6))}, None,
         "differ in left_arm_dims"),
        ({}, ("action", "max", 0.5), r"differ in action normalisation \(action\.max\)"),
        ({}, ("observation.state", "min", -0.5), r"differ in normalisation of observation\.state \(observation\.state\.min\)"),
    ],
)
def test_mismatched_experts_raise_naming_the_field(experts, dataset, tmp_path, overrides, stats_change, message):
    stats = None
    if stats_change:
        key, stat, shift = stats_change
        stats = {k: dict(v) for k, v in dataset[2].items()}
        stats[key][stat] = torch.as_tensor(stats[key][stat]) + shift
    make_expert(tmp_path / "tactile", dataset, "tactile", seed=2, stats=stats, **overrides)
    with pytest.raises(ValueError, match=message):
        compose([("rgb", experts["rgb"][1]), ("tactile", tmp_path / "tactile")], tmp_path / "c")


def test_cli_reports_bad_arguments_as_errors(experts, tmp_path, capsys):
    cases = [
        (["--expert", "rgb"], "--expert must be NAME=PATH"),
        (["--expert", f"rgb={experts['rgb'][1]}", "--expert", f"tactile={tmp_path}"], "missing config.json"),
        (["--expert", f"rgb={experts['rgb'][1]}"], "at least two"),
        (["--share-stats", str(tmp_path)], "at least two dataset roots"),
        (["--share-stats", str(tmp_path), str(tmp_path)], "has no meta/stats.json"),
        (["--expert", f"rgb={experts['rgb'][1]}", "--expert", f"tactile={experts['tactile'][1]}",
          "--fixed-weights", "1", "0"], "--fixed-weights needs --router-mode fixed"),
        (["--expert", f"rgb={experts['rgb'][1]}", "--expert", f"tactile={experts['tactile'][1]}",
          "--router-mode", "fixed", "--fixed-weights", "1", "0", "1"], "needs 2 or 4 `router_fixed_weights`"),
    ]
    for args, message in cases:
        with pytest.raises(SystemExit) as exit_info:
            main([*args, "--out", str(tmp_path / "out")])
        assert exit_info.value.code == 2
        assert message in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.timeout(480)  # above its two CLI runs' own limits
def test_router_only_training_through_lerobot_train_leaves_experts_bitwise_unchanged(experts, dataset, tmp_path):
    composed = tmp_path / "composed"
    bounded.run([sys.executable, "-m", "lerobot_hemidiff.cli.compose", "--expert", f"rgb={experts['rgb'][1]}",
                 "--expert", f"tactile={experts['tactile'][1]}", "--reference-dataset", str(dataset[0]),
                 "--out", str(composed)], check=True, env=ENV, timeout=120)
    out_dir = tmp_path / "train"
    cmd = [
        BIN / "lerobot-train", f"--policy.path={composed}", "--policy.train_router_only=true",
        "--dataset.repo_id=local/tiny", f"--dataset.root={dataset[0]}", "--policy.device=cpu",
        "--policy.optimizer_lr=1e-2", "--policy.scheduler_warmup_steps=0", "--steps=3", "--batch_size=4",
        "--num_workers=0", "--save_freq=3", "--log_freq=1", f"--output_dir={out_dir}", "--wandb.enable=false",
    ]
    result = bounded.run(cmd, env=ENV, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    log = result.stdout + result.stderr
    assert "loss_router" in log and "loss_rgb" not in log
    trained_dir = out_dir / "checkpoints" / "last" / "pretrained_model"
    before, after = load_file(composed / "model.safetensors"), load_file(trained_dir / "model.safetensors")
    expert_keys = [k for k in before if ".experts." in k]
    assert expert_keys and all(torch.equal(before[k], after[k]) for k in expert_keys)
    assert any(not torch.equal(before[k], after[k]) for k in before if k.startswith("model.router."))
    # lerobot-train replaces the checkpoint's statistics by the router dataset's meta/stats.json (unguarded): equal up
    # to the guard's float rounding here because the experts were trained with that dataset's statistics.
    trained = HemiDiffPolicy.from_pretrained(trained_dir)
    pre, _ = make_pre_post_processors(trained.config, pretrained_path=str(trained_dir))
    source, _ = make_pre_post_processors(trained.config, pretrained_path=str(composed))
    saved, composed_stats = (next(s for s in p.steps if type(s).__name__ == "NormalizerProcessorStep").state_dict()
                             for p in (pre, source))
    differing = [k for k, v in composed_stats.items() if not torch.allclose(saved[k], v, atol=1e-6)]
    assert not differing, differing


def test_share_stats_makes_experts_from_different_datasets_composable(dataset, tmp_path):
    other = write_tiny_dataset(tmp_path / "other", seed=1)
    roots = [tmp_path / "a", other]
    shutil.copytree(dataset[0], roots[0])
    own = [lerobot_train_stats(LeRobotDatasetMetadata("local/tiny", root=r)) for r in roots]
    make_expert(tmp_path / "rgb", dataset, "rgb", seed=1, stats=own[0])
    make_expert(tmp_path / "tactile", dataset, "tactile", seed=2, stats=own[1])
    with pytest.raises(ValueError, match="differ in action normalisation"):
        compose([("rgb", tmp_path / "rgb"), ("tactile", tmp_path / "tactile")], tmp_path / "c")

    main(["--share-stats", *map(str, roots)])
    shared = [lerobot_train_stats(LeRobotDatasetMetadata("local/tiny", root=r)) for r in roots]
    for key in ("action", "observation.state", "observation.tactile"):
        assert torch.allclose(torch.as_tensor(shared[0][key]["max"]), torch.as_tensor(shared[1][key]["max"]))
    low = torch.minimum(torch.as_tensor(own[0]["action"]["min"]), torch.as_tensor(own[1]["action"]["min"]))
    assert torch.all(torch.as_tensor(shared[0]["action"]["min"]) <= low + 1e-6)
    assert (roots[1] / "meta" / "stats.unshared.json").exists()
    make_expert(tmp_path / "rgb", dataset, "rgb", seed=1, stats=shared[0])
    make_expert(tmp_path / "tactile", dataset, "tactile", seed=2, stats=shared[1])
    composed = HemiDiffPolicy.from_pretrained(
        compose([("rgb", tmp_path / "rgb"), ("tactile", tmp_path / "tactile")], tmp_path / "c"))
    assert composed.expert_names == ["rgb", "tactile"]
