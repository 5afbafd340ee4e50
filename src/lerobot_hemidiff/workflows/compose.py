"""Separately trained HemiDiff experts merged into one HemiDiff checkpoint (`hemidiff-compose`).

    compose([("rgb", rgb_checkpoint), ("tactile", tactile_checkpoint)], out, router_mode="asymmetric")
    share_stats([root_a, root_b, root_paired])   # before training any expert

Each source is a `pretrained_model` directory (config.json, model.safetensors, the policy pre/post-processor files);
the pair (NAME, PATH) takes the expert named or of modality NAME from PATH (or its only expert) and renames it NAME.
The sources must agree on everything the experts' noise predictions depend on jointly (action layout, windows,
noise schedule, U-Net architecture, normalisation of the action and of every key two experts read): the first
difference is raised as a ValueError naming the field. The output holds one config (the chosen experts, the union of
the keys they read, the requested router), one model.safetensors (each expert's sampling weights, i.e. its EMA copy
when it has one, in both `model.experts.i` and `ema_model.experts.i`; a freshly initialised router) and pipelines
whose normaliser statistics are the union of the sources'. Train the router afterwards with
`lerobot-train --policy.path=OUT --policy.train_router_only=true ...` on data carrying every modality.

lerobot-train normalises with the training dataset's `meta/stats.json` (also under `--policy.path`, where it replaces the
checkpoint's statistics), so experts from different datasets compose only if those datasets share statistics:
`share_stats` writes one aggregated, guarded set into every dataset (keeping the original as UNSHARED_STATS_PATH).
"""

from __future__ import annotations

import copy
import dataclasses
import logging
import shutil
from pathlib import Path

import torch
from lerobot.configs.types import PolicyFeature
from lerobot.datasets.compute_stats import aggregate_stats
from lerobot.datasets.io_utils import load_stats, write_stats
from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata
from lerobot.datasets.utils import STATS_PATH
from lerobot.policies.factory import make_pre_post_processors
from lerobot.processor import NormalizerProcessorStep, UnnormalizerProcessorStep
from lerobot.utils.constants import ACTION, OBS_STATE
from safetensors.torch import load_file
from torch import Tensor

from lerobot_hemidiff.configuration_hemidiff import ROUTER_MODES, ExpertSpec, HemiDiffConfig
from lerobot_hemidiff.modeling_hemidiff import HemiDiffPolicy, check_state_dict
from lerobot_hemidiff.normalization import guard_stats

logger = logging.getLogger(__name__)

SHARED_FIELDS = (
    "n_obs_steps", "horizon", "n_action_steps", "left_arm_dims", "right_arm_dims",
    "noise_scheduler_type", "num_train_timesteps", "beta_schedule", "beta_start", "beta_end", "prediction_type",
    "clip_sample", "clip_sample_range", "down_dims", "kernel_size", "n_groups", "diffusion_step_embed_dim",
    "use_film_scale_modulation", "normalization_mapping",
)
"""Config fields every composed expert must share (windows, arm layout, noise schedule, U-Net, normalisation modes)."""

UNSHARED_STATS_PATH = STATS_PATH.replace("stats.json", "stats.unshared.json")
"""Where `--share-stats` keeps a dataset's own statistics (meta/stats.unshared.json)."""

Stats = dict[str, dict[str, Tensor]]


@dataclasses.dataclass
class Source:
    """One chosen expert of one checkpoint: its spec, sampling weights and normalisation statistics."""

    name: str
    path: Path
    config: HemiDiffConfig
    spec: ExpertSpec
    weights: dict[str, Tensor]  # the expert's sampling weights, keys relative to `experts.<index>.`
    input_stats: Stats  # the normaliser's statistics (observations and action)
    output_stats: Stats  # the unnormaliser's statistics (action)
    reference: dict[str, Tensor]  # the coordination reference buffers (`coordination.reference.*`)

    @property
    def read_keys(self) -> list[str]:
        """Observation keys the expert reads (always including the state)."""
        return [OBS_STATE, *self.spec.input_keys]


def _stats_of(pipeline, step_type) -> Stats:
    steps = [s for s in pipeline.steps if isinstance(s, step_type)]
    if len(steps) != 1:
        raise ValueError(f"Expected one {step_type.__name__} in the saved pipeline, found {len(steps)}.")
    stats: Stats = {}
    for flat_key, tensor in steps[0].state_dict().items():
        key, stat = flat_key.rsplit(".", 1)
        stats.setdefault(key, {})[stat] = tensor
    return stats


def load_source(name: str, path: Path) -> Source:
    """Read one expert of the HemiDiff checkpoint at `path` (a pretrained_model directory)."""
    path = Path(path)
    if (path / "pretrained_model").is_dir():
        path = path / "pretrained_model"
    missing = [f for f in ("config.json", "model.safetensors") if not (path / f).is_file()]
    if missing:
        raise ValueError(f"Expert {name!r}: {path} is not a HemiDiff checkpoint (missing {', '.join(missing)}).")
    config = HemiDiffConfig.from_pretrained(path)
    if not isinstance(config, HemiDiffConfig):
        raise ValueError(f"Expert {name!r}: {path} holds a {config.type!r} policy, not hemidiff.")
    config.validate_features()
    matches = [i for i, s in enumerate(config.experts) if name in (s.name, s.modality)]
    if len(config.experts) == 1:
        index = 0
    elif len(matches) == 1:
        index = matches[0]
    else:
        raise ValueError(
            f"Expert {name!r}: {path} has experts {[s.name for s in config.experts]}; name exactly one of them "
            "(by name or modality) or give a single-expert checkpoint."
        )
    state = load_file(path / "model.safetensors")
    copy_prefix = "ema_model" if config.use_ema and any(k.startswith("ema_model.") for k in state) else "model"
    prefix = f"{copy_prefix}.experts.{index}."
    weights = {k[len(prefix):]: v for k, v in state.items() if k.startswith(prefix)}
    if not weights:
        raise ValueError(f"Expert {name!r}: {path}/model.safetensors has no tensors under {prefix!r}.")
    pre, post = make_pre_post_processors(config, pretrained_path=str(path))
    spec = dataclasses.replace(copy.deepcopy(config.experts[index]), name=name)
    reference = {k: v for k, v in state.items() if k.startswith("coordination.reference.")}
    return Source(name, path, config, spec, weights, _stats_of(pre, NormalizerProcessorStep),
                  _stats_of(post, UnnormalizerProcessorStep), reference)


def _plain(value):
    """Lists/tuples -> tuples, dicts -> sorted items, recursively, so JSON-loaded and default values compare."""
    if isinstance(value, (list, tuple)):
        return tuple(_plain(v) for v in value)
    if isinstance(value, dict):
        return tuple(sorted((str(k), _plain(v)) for k, v in value.items()))
    return value


def _shown(value) -> str:
    return str(list(value) if isinstance(value, tuple) else value)


def _check_stats(a: Source, b: Source, a_stats: Stats, b_stats: Stats, keys: set[str]) -> None:
    for key in sorted(keys & set(a_stats) & set(b_stats)):
        for stat in sorted(set(a_stats[key]) & set(b_stats[key])):
            x, y = a_stats[key][stat], b_stats[key][stat]
            if x.shape != y.shape or not torch.allclose(x, y, rtol=1e-5, atol=1e-6):
                label = "action normalisation" if key == ACTION else f"normalisation of {key}"
                if x.shape != y.shape:
                    diff = f"shapes {tuple(x.shape)} vs {tuple(y.shape)}"
                else:
                    diff = f"{[round(v, 5) for v in x.flatten().tolist()]} vs {[round(v, 5) for v in y.flatten().tolist()]}" if x.numel() <= 16 else \
                        f"max |difference| {(x - y).abs().max().item():.6g}"
                raise ValueError(
                    f"experts {a.name!r} and {b.name!r} differ in {label} ({key}.{stat}): {diff}. Train every expert "
                    "with the same statistics for the keys they share (see docs/heterogeneous.md)."
                )


def check_compatible(sources: list[Source]) -> None:
    """Raise ValueError naming the first field in which two sources differ."""
    first = sources[0]
    for other in sources[1:]:
        pair = f"experts {first.name!r} and {other.name!r}"
        a_action, b_action = first.config.action_feature, other.config.action_feature
        if tuple(a_action.shape) != tuple(b_action.shape):
            raise ValueError(f"{pair} differ in action feature shape: {tuple(a_action.shape)} vs {tuple(b_action.shape)}")
        for name in SHARED_FIELDS:
            x, y = getattr(first.config, name), getattr(other.config, name)
            if _plain(x) != _plain(y):
                raise ValueError(f"{pair} differ in {name}: {_shown(x)} vs {_shown(y)}")
    features: dict[str, tuple[Source, PolicyFeature]] = {}
    for source in sources:
        for key in source.read_keys:
            feature = source.config.input_features[key]
            if key in features:
                seen_by, seen = features[key]
                if (seen.type, tuple(seen.shape)) != (feature.type, tuple(feature.shape)):
                    raise ValueError(
                        f"experts {seen_by.name!r} and {source.name!r} differ in feature {key}: "
                        f"{seen.type.value} {tuple(seen.shape)} vs {feature.type.value} {tuple(feature.shape)}"
                    )
            else:
                features[key] = (source, feature)
    for i, a in enumerate(sources):
        for b in sources[i + 1:]:
            shared = ({ACTION} | set(a.read_keys)) & ({ACTION} | set(b.read_keys))
            _check_stats(a, b, a.input_stats, b.input_stats, shared)
            _check_stats(a, b, a.output_stats, b.output_stats, {ACTION})


def _union_stats(sources: list[Source], attribute: str, keys_of) -> Stats:
    union: Stats = {}
    for source in sources:
        stats = getattr(source, attribute)
        for key in keys_of(source):
            if key in stats:
                union.setdefault(key, {}).update({s: t for s, t in stats[key].items() if s not in union.get(key, {})})
    return union


def composed_config(sources: list[Source], router_mode: str, fixed_weights: list[float]) -> HemiDiffConfig:
    """The first source's config with the chosen experts, the keys they read and the requested router."""
    base = sources[0].config
    features = {key: s.config.input_features[key] for s in reversed(sources) for key in s.read_keys}
    config = copy.deepcopy(base)
    config.input_features = {k: features[k] for k in sorted(features, key=lambda k: (k != OBS_STATE, k))}
    config.output_features = {ACTION: base.action_feature}
    config.experts = [copy.deepcopy(s.spec) for s in sources]
    config.modalities, config.train_experts, config.disabled_modalities = [], [], []
    config.feature_concat = False
    config.train_router_only = False
    config.router_mode = router_mode
    config.router_fixed_weights = list(fixed_weights)
    config.pretrained_path = None
    config.push_to_hub, config.repo_id = False, None
    config.validate_features()
    return config


def compose(
    experts: list[tuple[str, Path]],
    out: Path,
    router_mode: str = "asymmetric",
    fixed_weights: list[float] | None = None,
    seed: int = 0,
    reference_dataset: Path | None = None,
) -> Path:
    """Write one HemiDiff checkpoint to `out` from (name, checkpoint path) pairs; returns `out`. The coordination
    reference comes from `reference_dataset` (a LeRobot dataset root) if given, else from the first expert's checkpoint.
    """
    if len(experts) < 2:
        raise ValueError(f"Compose needs at least two --expert NAME=PATH, got {len(experts)}.")
    names = [name for name, _ in experts]
    if len(set(names)) != len(names):
        raise ValueError(f"Expert names must be unique, got {names}.")
    if router_mode not in ROUTER_MODES:
        raise ValueError(f"--router-mode must be one of {ROUTER_MODES}, got {router_mode!r}.")
    if fixed_weights and router_mode != "fixed":
        raise ValueError(f"--fixed-weights needs --router-mode fixed, got {router_mode!r}.")
    sources = [load_source(name, path) for name, path in experts]
    check_compatible(sources)
    config = composed_config(sources, router_mode, fixed_weights or [])
    input_stats = _union_stats(sources, "input_stats", lambda s: [ACTION, *s.read_keys])
    output_stats = _union_stats(sources, "output_stats", lambda s: [ACTION])
    meta = LeRobotDatasetMetadata("local/reference", root=reference_dataset) if reference_dataset else None

    torch.manual_seed(seed)
    policy = HemiDiffPolicy(config, dataset_stats=input_stats, dataset_meta=meta)
    state = policy.state_dict()
    if meta is None:
        state.update(sources[0].reference)
    copies = ["model", "ema_model"] if policy.ema_model is not None else ["model"]
    for i, source in enumerate(sources):
        expected = {k[len(f"model.experts.{i}."):]: v for k, v in state.items() if k.startswith(f"model.experts.{i}.")}
        check_state_dict(expected, source.weights, f"{source.path} (expert {source.name!r})")
        for copy_name in copies:
            state.update({f"{copy_name}.experts.{i}.{k}": v.clone() for k, v in source.weights.items()})
    policy.load_state_dict(state, strict=True)

    features = {**config.input_features, **config.output_features}
    pre, post = make_pre_post_processors(
        sources[0].config,
        pretrained_path=str(sources[0].path),
        preprocessor_overrides={"normalizer_processor": {
            "stats": input_stats, "features": features, "norm_map": config.normalization_mapping}},
        postprocessor_overrides={"unnormalizer_processor": {
            "stats": output_stats, "features": config.output_features, "norm_map": config.normalization_mapping}},
    )
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    policy.save_pretrained(out)
    pre.save_pretrained(out)
    post.save_pretrained(out)
    logger.info("Composed %s into %s (router %s).", names, out, router_mode)
    return out


def share_stats(roots: list[Path]) -> dict[str, dict]:
    """Write the aggregate of the datasets' statistics, guarded as HemiDiff's processor guards them (default
    `normalization_min_range`, `normalization_min_std`), into every dataset's meta/stats.json (each keeps its own keys;
    the first original is kept as UNSHARED_STATS_PATH). Returns the shared statistics."""
    if len(roots) < 2:
        raise ValueError(f"--share-stats needs at least two dataset roots, got {len(roots)}.")
    own = []
    for root in map(Path, roots):
        stats = load_stats(root)
        if stats is None:
            raise ValueError(f"{root} has no {STATS_PATH}: not a LeRobot dataset root.")
        own.append(stats)
    shared = guard_stats(aggregate_stats(own), HemiDiffConfig.normalization_min_range, HemiDiffConfig.normalization_min_std)
    for root, stats in zip(map(Path, roots), own, strict=True):
        backup = root / UNSHARED_STATS_PATH
        if not backup.exists():
            shutil.copyfile(root / STATS_PATH, backup)
        write_stats({key: shared[key] for key in stats}, root)
    return shared
