"""Configuration of the HemiDiff policy (`--policy.type=hemidiff`).

HemiDiff (Hemispheric Diffusion) composes several modality experts, each a full conditional 1D U-Net that predicts
the noise of the WHOLE bimanual action chunk from one modality plus proprioception, with per-arm router weights and
binary arm masks (Eq. 10-11 of the paper), optionally guided by a coordination energy on the relative end-effector
pose (Eq. 8-9). Every field below can be set from the command line, e.g. `--policy.router_mode=uniform`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

from gym_bimanual.constants import ARM_DIMS, ARM_JOINT_DIMS
from lerobot.configs import NormalizationMode, PreTrainedConfig
from lerobot.optim import AdamWConfig, DiffuserSchedulerConfig
from lerobot.utils.constants import ACTION, OBS_STATE

from .corruptions import CORRUPTIONS, check_corruptions, keys_by_modality
from .modalities import (
    MODALITIES,
    check_feature_shape,
    expected_key,
    key_modality,
    modality_keys,
    sensor_modalities,
    table_row,
)

logger = logging.getLogger(__name__)

ROUTER_MODES = ("asymmetric", "global", "uniform", "fixed")
COORDINATION_MODES = ("time", "proprio")
"""`coordination_mode` values: reference at the episode step since reset, or at the nearest demonstration state."""
RGB_BACKBONES = ("resnet18", "resnet34", "resnet50", "resnet101", "resnet152")
"""`vision_backbone` values: torchvision ResNets (the spatial-softmax head reads their last feature map)."""
NOISE_SCHEDULERS = ("DDPM", "DDIM", "DPMSolver")
"""`noise_scheduler_type` values: diffusers' DDPM, DDIM and DPM-Solver++ (2nd-order multistep)."""
PREDICTION_TYPES = ("epsilon", "sample")
"""`prediction_type` values: what every expert's U-Net predicts (the noise, or the clean action chunk)."""
POINT_CHANNELS = ("all", "xyz")
"""`point_channels` values: every channel of a point cloud (xyz + colour), or xyz only (DP3's choice)."""


@dataclass
class ExpertSpec:
    """One modality expert: an encoder for one modality (plus `observation.state`) and its own U-Net."""

    # Unique expert name, used in logs, checkpoints and `disabled_modalities` (e.g. "rgb", "tactile").
    name: str = "rgb"
    # Which encoder to build: one of rgb, pointcloud, semantic, tactile, state, concat.
    modality: str = "rgb"
    # Observation keys the encoder reads; empty = the modality's default keys found in the dataset's features.
    input_keys: list[str] = field(default_factory=list)
    # Size of the encoder's output feature per camera / point cloud / tactile array and observation step.
    feature_dim: int = 64
    # (rgb) torchvision ResNet variant used as backbone.
    vision_backbone: str = "resnet18"
    # (rgb) Pretrained backbone weights: None (train from scratch, offline-safe), a torchvision weights name
    # (downloads, so online only) or a local path to a state dict. Requires use_group_norm=False.
    pretrained_backbone_weights: str | None = None
    # (rgb) Replace BatchNorm by GroupNorm in the backbone (Diffusion Policy's choice when training from scratch).
    use_group_norm: bool = True
    # (rgb) (H, W) every camera image is resized to inside the policy, before the crop (as LeRobot diffusion's
    # `resize_shape`), e.g. [96, 128] to train on ALOHA's 480x640 cameras on a CPU; None = the dataset's size.
    resize_shape: tuple[int, int] | None = None
    # (rgb) (H, W) crop of the (resized) image: random in training, centre at evaluation; None = no crop.
    crop_shape: tuple[int, int] | None = None
    # (rgb) Whether the training crop is random (evaluation always uses a centre crop).
    crop_is_random: bool = True
    # (rgb) Number of keypoints of the spatial-softmax head.
    spatial_softmax_num_keypoints: int = 32
    # (rgb) One backbone shared by all cameras instead of one per camera.
    share_camera_encoder: bool = False
    # (pointcloud, semantic) Hidden sizes of the per-point PointNet MLP (DP3 style).
    point_hidden_dims: tuple[int, ...] = (64, 128, 256)
    # (pointcloud) Channels the encoder reads: "all" (xyz + colour) or "xyz" (DP3's default: appearance and
    # lighting cannot reach the expert). A semantic key always keeps its feature channels.
    point_channels: str = "all"
    # (pointcloud, semantic) Crop box [[x_min, y_min, z_min], [x_max, y_max, z_max]] in the dataset's units
    # (metres), applied by the policy in training and evaluation; inside it xyz is mapped from the box to [-1, 1].
    # A sample without a point in the box masks the expert. None = no crop.
    workspace_box: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None
    # (pointcloud, semantic) Points kept per cloud by farthest-point sampling in metres (deterministic, the same in
    # training and evaluation; fewer points in the box are repeated). None = every point of the input (or the box).
    num_points: int | None = None
    # (pointcloud, semantic) Training only: std of the Gaussian noise added to every point's xyz, metres; 0 = off.
    point_jitter_std: float = 0.0
    # (pointcloud, semantic) Training only: bound per axis of one uniform random translation of all the points of a
    # sample (every observation step), metres; 0 = off.
    point_translation: float = 0.0
    # (pointcloud, semantic) Training only: fraction of the points dropped at random before sampling; 0 = off.
    point_dropout: float = 0.0
    # (tactile) Channels of the small CNN over the finger pads.
    tactile_channels: tuple[int, ...] = (16, 32)

    def value_rules(self) -> list[tuple[str, bool, str]]:
        """(field, value is allowed, the allowed values in words), as `HemiDiffConfig._value_rules`."""
        box = self.workspace_box
        return [
            ("feature_dim", self.feature_dim >= 1, "an integer >= 1"),
            ("vision_backbone", self.vision_backbone in RGB_BACKBONES, f"one of {RGB_BACKBONES}"),
            ("spatial_softmax_num_keypoints", self.spatial_softmax_num_keypoints >= 1, "an integer >= 1"),
            ("resize_shape", self.resize_shape is None or (len(self.resize_shape) == 2 and min(self.resize_shape) >= 1),
             "null or [H, W] with H, W >= 1"),
            ("crop_shape", self.crop_shape is None or (len(self.crop_shape) == 2 and min(self.crop_shape) >= 1),
             "null or [H, W] with H, W >= 1"),
            ("point_hidden_dims", len(self.point_hidden_dims) >= 1 and min(self.point_hidden_dims) >= 1,
             "a non-empty list of widths >= 1"),
            ("point_channels", self.point_channels in POINT_CHANNELS
             and (not table_row(self.modality).keeps_all_channels or self.point_channels == "all"),
             f"one of {POINT_CHANNELS} ('all' for a semantic expert: its feature channels are the modality)"),
            ("workspace_box", box is None or (len(box) == 2 and all(len(corner) == 3 for corner in box)
                                              and all(low < high for low, high in zip(*box, strict=True))),
             "null or [[x_min, y_min, z_min], [x_max, y_max, z_max]] in metres with every min < max"),
            ("num_points", self.num_points is None or self.num_points >= 1, "null or an integer >= 1"),
            ("point_jitter_std", self.point_jitter_std >= 0.0, ">= 0 (metres; 0 = off)"),
            ("point_translation", self.point_translation >= 0.0, ">= 0 (metres; 0 = off)"),
            ("point_dropout", 0.0 <= self.point_dropout < 1.0, "in [0, 1)"),
            ("tactile_channels", len(self.tactile_channels) >= 1 and min(self.tactile_channels) >= 1,
             "a non-empty list of channels >= 1"),
        ]


def check_rules(obj, rules: list[tuple[str, bool, str]], owner: str = "") -> None:
    """Raise a ValueError naming the first rule's field, its value and the allowed values, where a rule fails."""
    for name, ok, allowed in rules:
        if not ok:
            raise ValueError(f"{owner}`{name}` must be {allowed}, got {getattr(obj, name)!r}.")


@PreTrainedConfig.register_subclass("hemidiff")
@dataclass
class HemiDiffConfig(PreTrainedConfig):
    """HemiDiff policy configuration. Defaults follow the paper where it is specific, sized for CPU otherwise."""

    # --- Observation / action windows (paper: 2 obs steps, horizon 16, 8 executed actions) ---
    # Number of past observation steps (including the current one) each expert is conditioned on.
    n_obs_steps: int = 2
    # Length of the denoised action chunk.
    horizon: int = 16
    # Number of actions of each chunk executed before re-planning.
    n_action_steps: int = 8
    # Frames dropped at the end of each episode when sampling training windows (as lerobot's DP).
    drop_n_last_frames: int = 7

    # Normalisation per feature type (point clouds and tactile travel as STATE: min-max per channel).
    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.MEAN_STD,
            "STATE": NormalizationMode.MIN_MAX,
            "ENV": NormalizationMode.MIN_MAX,
            "ACTION": NormalizationMode.MIN_MAX,
        }
    )
    # Smallest (max - min) range used by min-max normalisation, in the feature's units; narrower ranges are widened
    # symmetrically, so a dimension that is nearly constant in the demos cannot blow up once a rollout leaves them.
    normalization_min_range: float = 0.1
    # Smallest standard deviation used by mean-std normalisation.
    normalization_min_std: float = 1e-3

    # --- Experts ---
    # Expert specs; empty = one expert per modality found in the dataset's features (restricted by `modalities`).
    experts: list[ExpertSpec] = field(default_factory=list)
    # Modalities to derive experts for when `experts` is empty; empty = every sensor modality in the dataset
    # (a state-only dataset gets one `state` expert, logged). A modality the dataset lacks is an error.
    modalities: list[str] = field(default_factory=list)
    # Feature Concat baseline / "w/o modality experts" ablation: ONE expert whose encoder concatenates all modalities.
    feature_concat: bool = False
    # Experts (by name or modality) masked at inference, without retraining: weight 0, the rest renormalised.
    disabled_modalities: list[str] = field(default_factory=list)
    # Build and train only these experts (by name or modality), e.g. [tactile] to train a tactile expert alone on
    # its own dataset; compose checkpoints later with `hemidiff-compose`. Empty = every expert.
    train_experts: list[str] = field(default_factory=list)
    # Freeze every expert and train only the router (after composing separately trained experts).
    train_router_only: bool = False

    # --- Arms ---
    # Action dimensions of the left arm (joints and gripper): they define the mask M_L.
    left_arm_dims: list[int] = field(default_factory=lambda: list(ARM_DIMS["left"]))
    # Action dimensions of the right arm (joints and gripper): they define the mask M_R.
    right_arm_dims: list[int] = field(default_factory=lambda: list(ARM_DIMS["right"]))

    # --- Router ---
    # asymmetric: per-arm softmax (the paper); global: one softmax for both arms (Eq. 3); uniform: equal fixed
    # weights (the "w/o asymmetric router" ablation); fixed: `router_fixed_weights`.
    router_mode: str = "asymmetric"
    # Hidden width of the router MLP.
    router_hidden_dim: int = 128
    # Fixed weights for router_mode=fixed: N values (both arms) or 2N values (left arm's N, then right arm's N).
    router_fixed_weights: list[float] = field(default_factory=list)
    # Probability of masking each expert per sample while training the router (never all of them), so that
    # inference-time masking stays in distribution.
    router_modality_dropout: float = 0.1
    # Synthetic corruptions of the router's training observations, by name (`corruptions.CORRUPTIONS`, e.g.
    # [rgb_gamma,tactile_dead_pad]; docs/robustness.md), so that the router learns to give less weight to an expert
    # whose modality is corrupted: each training sample gets one of them with probability `router_corruption_prob`.
    # Needs `train_router_only=true`; never applied at evaluation; empty = off.
    router_corruptions: list[str] = field(default_factory=list)
    # Probability that a router training sample is corrupted by one of `router_corruptions`, drawn uniformly.
    router_corruption_prob: float = 0.5

    # --- Coordination energy expert (Eq. 8-9) ---
    # Guidance strength lambda (the paper's 1.0); 0 = unguided sampling, exactly.
    coordination_lambda: float = 1.0
    # Sliding window W_ref (odd) of the demonstrations' mean relative pose.
    coordination_window: int = 5
    # (translation, rotation) weights of the energy: squared metres and squared radians.
    coordination_weights: tuple[float, float] = (1000.0, 50.0)
    # Reference lookup: `time` (episode step since reset) or `proprio` (nearest demonstration proprioception).
    coordination_mode: str = "time"
    # Clip on the norm of each chunk's energy gradient; None = no clipping.
    coordination_grad_clip: float | None = 100.0
    # Guide only the last k (least noisy) reverse steps; None = every step (the paper). The energy is defined on
    # clean actions: at the noisy early steps its gradient pushes the whole chunk by the energy of noise.
    coordination_last_k_steps: int | None = 10
    # Robot for forward kinematics: a packaged robot's name, `gym_bimanual` (this suite's arms) or `gym_aloha`
    # (gym-aloha's vx300s, LeRobot's ALOHA sim), or an MJCF/URDF path; None = gym_bimanual. Its text is stored in the
    # checkpoint, so a trained policy carries its kinematics.
    robot_description: str | None = None
    # Left arm's base body/link and TCP site/body/link in the robot description; None = the packaged robot's.
    left_arm_chain: tuple[str, str] | None = None
    # Right arm's base body/link and TCP site/body/link in the robot description; None = the packaged robot's.
    right_arm_chain: tuple[str, str] | None = None
    # Action dims of the left arm's joints in chain order (grippers stay outside FK).
    left_arm_joint_dims: list[int] = field(default_factory=lambda: list(ARM_JOINT_DIMS["left"]))
    # Action dims of the right arm's joints in chain order.
    right_arm_joint_dims: list[int] = field(default_factory=lambda: list(ARM_JOINT_DIMS["right"]))

    # --- U-Net (shared architecture of every expert; defaults sized for 2-core CPU training) ---
    # Channels of each U-Net stage (the paper's code uses (128, 256, 512)).
    down_dims: tuple[int, ...] = (64, 128, 256)
    # Temporal convolution kernel size.
    kernel_size: int = 5
    # GroupNorm groups in the U-Net blocks.
    n_groups: int = 8
    # Size of the diffusion-step embedding.
    diffusion_step_embed_dim: int = 128
    # FiLM with scale and bias (True) or bias only.
    use_film_scale_modulation: bool = True
    # Recompute U-Net activations in the backward pass to save memory (slower).
    gradient_checkpointing: bool = False

    # --- Noise scheduler ---
    # DDPM, DDIM or DPMSolver (DPM-Solver++ 2M), all from diffusers; the same trained model serves each.
    noise_scheduler_type: str = "DDPM"
    # Diffusion steps of the forward process.
    num_train_timesteps: int = 100
    # Reverse steps at inference; None = num_train_timesteps.
    num_inference_steps: int | None = None
    # Beta schedule name as in diffusers.
    beta_schedule: str = "squaredcos_cap_v2"
    # First beta of linear schedules.
    beta_start: float = 0.0001
    # Last beta of linear schedules.
    beta_end: float = 0.02
    # What the U-Nets predict: the noise ("epsilon") or the clean action chunk ("sample"); the composition is the
    # same weighted sum of either (linear in the prediction, weights summing to 1 per arm).
    prediction_type: str = "epsilon"
    # Clip the denoised sample to [-clip_sample_range, clip_sample_range] (actions are min-max normalised).
    clip_sample: bool = True
    # Clipping range of the denoised sample.
    clip_sample_range: float = 1.0
    # Mask padded actions (beyond an episode's end) out of every loss. Off, as in LeRobot's and the original
    # Diffusion Policy: the padding repeats the episode's last action, so the policy learns to hold its final pose
    # (the demonstrations end at success).
    do_mask_loss_for_padding: bool = False

    # --- EMA (Diffusion Policy's schedule) ---
    # Keep an exponential moving average of the weights, used for sampling and saved in the checkpoint.
    use_ema: bool = True
    # EMA warm-up power: decay = 1 - (1 + step) ** -power.
    ema_power: float = 0.75
    # Upper bound of the EMA decay.
    ema_max_decay: float = 0.9999

    # --- Optimiser (paper: AdamW 1e-4, cosine with warm-up) ---
    # Learning rate.
    optimizer_lr: float = 1e-4
    # AdamW betas.
    optimizer_betas: tuple[float, float] = (0.95, 0.999)
    # AdamW epsilon.
    optimizer_eps: float = 1e-8
    # AdamW weight decay.
    optimizer_weight_decay: float = 1e-6
    # Learning-rate schedule (diffusers' get_scheduler name).
    scheduler_name: str = "cosine"
    # Warm-up steps of the learning-rate schedule.
    scheduler_warmup_steps: int = 500

    def __post_init__(self):
        super().__post_init__()
        try:
            self._validate_values()
        except ValueError as err:
            # draccus replaces this error by "Couldn't instantiate class HemiDiffConfig": log it so that a
            # `lerobot-train` / `lerobot-eval` user sees which field is wrong.
            logger.error("HemiDiffConfig: %s", err)
            raise

    def _validate_values(self) -> None:
        """Raise a ValueError naming the first field whose value is out of its allowed set or range; fill in the
        packaged robot's arm chains where none are given."""
        check_rules(self, self._value_rules())
        if self.left_arm_chain is None or self.right_arm_chain is None:
            from .coordination.kinematics import robot_chains  # here: coordination imports this module

            chains = robot_chains(self.robot_description)  # a description that is not a packaged robot raises
            self.left_arm_chain = self.left_arm_chain or chains["left"]
            self.right_arm_chain = self.right_arm_chain or chains["right"]
        if self.noise_scheduler_type == "DPMSolver" and self.clip_sample and self.clip_sample_range != 1.0:
            raise ValueError(
                "`noise_scheduler_type=DPMSolver` clips the sample to [-1, 1] only: `clip_sample_range` must be 1.0 "
                f"(or `clip_sample` false), got {self.clip_sample_range}."
            )
        for spec in self.experts:
            _check_modality(spec)
            check_rules(spec, spec.value_rules(), owner=f"Expert {spec.name!r}: ")
        for modality in self.modalities:
            if modality not in MODALITIES:
                raise ValueError(f"Unknown modality {modality!r} in `modalities`; known: {MODALITIES}.")
        if self.n_action_steps > self.horizon - self.n_obs_steps + 1:
            raise ValueError(
                f"`n_action_steps` ({self.n_action_steps}) must be <= horizon - n_obs_steps + 1 "
                f"({self.horizon - self.n_obs_steps + 1})."
            )
        self._check_coordination_normalisation()
        factor = 2 ** (len(self.down_dims) - 1)
        if self.horizon % factor != 0:
            raise ValueError(
                f"`horizon` ({self.horizon}) must be a multiple of the U-Net's downsampling factor {factor} "
                f"(len(down_dims) = {len(self.down_dims)})."
            )

    def _check_coordination_normalisation(self) -> None:
        """Coordination guidance unnormalises the actions (and, in ``proprio`` mode, matches the state) as min-max
        normalised: any other normalisation of those feature types would put the energy on wrong joint angles."""
        if self.coordination_lambda == 0:
            return
        needed = ["ACTION"] + (["STATE"] if self.coordination_mode == "proprio" else [])
        for feature_type in needed:
            mode = self.normalization_mapping.get(feature_type)
            if mode is None or NormalizationMode(mode) != NormalizationMode.MIN_MAX:
                got = mode.value if isinstance(mode, NormalizationMode) else mode
                raise ValueError(
                    f"coordination guidance (`coordination_lambda`={self.coordination_lambda}, `coordination_mode`="
                    f"{self.coordination_mode}) needs {feature_type} normalised MIN_MAX, but `normalization_mapping` "
                    f"gives {got}: set --policy.normalization_mapping's {feature_type} to MIN_MAX, or "
                    "--policy.coordination_lambda=0 to sample unguided."
                )

    def _value_rules(self) -> list[tuple[str, bool, str]]:
        """(field, value is allowed, the allowed values in words) for every field with a fixed set or range."""
        steps = self.num_inference_steps
        last_k = self.coordination_last_k_steps
        return [
            ("router_mode", self.router_mode in ROUTER_MODES, f"one of {ROUTER_MODES}"),
            ("noise_scheduler_type", self.noise_scheduler_type in NOISE_SCHEDULERS, f"one of {NOISE_SCHEDULERS}"),
            ("prediction_type", self.prediction_type in PREDICTION_TYPES, f"one of {PREDICTION_TYPES}"),
            ("coordination_mode", self.coordination_mode in COORDINATION_MODES, f"one of {COORDINATION_MODES}"),
            ("n_obs_steps", self.n_obs_steps >= 1, "an integer >= 1"),
            ("horizon", self.horizon >= 1, "an integer >= 1"),
            ("n_action_steps", self.n_action_steps >= 1, "an integer >= 1"),
            ("drop_n_last_frames", self.drop_n_last_frames >= 0, "an integer >= 0"),
            ("down_dims", len(self.down_dims) >= 1 and min(self.down_dims) >= 1, "a non-empty list of channels >= 1"),
            ("num_train_timesteps", self.num_train_timesteps >= 1, "an integer >= 1"),
            ("num_inference_steps", steps is None or 1 <= steps <= self.num_train_timesteps,
             f"null or an integer in [1, num_train_timesteps={self.num_train_timesteps}]"),
            ("router_modality_dropout", 0.0 <= self.router_modality_dropout < 1.0, "in [0, 1)"),
            ("router_corruptions", set(self.router_corruptions) <= set(CORRUPTIONS),
             f"a list of names from {tuple(CORRUPTIONS)}"),
            ("router_corruption_prob", 0.0 < self.router_corruption_prob <= 1.0, "in (0, 1]"),
            ("coordination_lambda", self.coordination_lambda >= 0.0, ">= 0 (0 = unguided)"),
            ("coordination_window", self.coordination_window >= 1 and self.coordination_window % 2 == 1,
             "a positive odd integer"),
            ("coordination_last_k_steps", last_k is None or last_k >= 1, "null or an integer >= 1"),
            ("normalization_min_range", self.normalization_min_range >= 0.0, ">= 0"),
            ("normalization_min_std", self.normalization_min_std >= 0.0, ">= 0"),
            ("ema_max_decay", 0.0 <= self.ema_max_decay <= 1.0, "in [0, 1]"),
            ("optimizer_lr", self.optimizer_lr > 0.0, "> 0"),
        ]

    # ------------------------------------------------------------------ lerobot hooks
    def get_optimizer_preset(self) -> AdamWConfig:
        return AdamWConfig(
            lr=self.optimizer_lr,
            betas=self.optimizer_betas,
            eps=self.optimizer_eps,
            weight_decay=self.optimizer_weight_decay,
        )

    def get_scheduler_preset(self) -> DiffuserSchedulerConfig:
        return DiffuserSchedulerConfig(name=self.scheduler_name, num_warmup_steps=self.scheduler_warmup_steps)

    @property
    def observation_delta_indices(self) -> list:
        return list(range(1 - self.n_obs_steps, 1))

    @property
    def action_delta_indices(self) -> list:
        return list(range(1 - self.n_obs_steps, 1 - self.n_obs_steps + self.horizon))

    @property
    def reward_delta_indices(self) -> None:
        return None

    # ------------------------------------------------------------------ features
    @property
    def action_dim(self) -> int:
        return self.action_feature.shape[0]

    def _describe_inputs(self) -> str:
        """What the dataset offers, for error messages: its modalities and observation keys."""
        modalities = [*sensor_modalities(self.input_features), "state"]
        return f"the dataset has modalities {modalities} (observation keys {list(self.input_features or {})})"

    def derive_experts(self) -> list[ExpertSpec]:
        """The experts used when `experts` is empty: one per modality of `modalities` (empty: every sensor modality
        of the dataset), or one concat expert. A requested modality the dataset lacks raises; with nothing requested
        and no sensor modality in the dataset, one `state` expert is built and logged."""
        if self.feature_concat:
            keys = modality_keys("concat", self.input_features)
            return [ExpertSpec(name="concat", modality="concat", input_keys=keys)]
        missing = [m for m in self.modalities if table_row(m).reads_keys and not modality_keys(m, self.input_features)]
        if missing:
            raise ValueError(f"`modalities` requests {missing}, which the dataset lacks: {self._describe_inputs()}.")
        wanted = self.modalities or sensor_modalities(self.input_features)
        if not wanted:
            logger.warning("HemiDiff: no modality requested and the dataset has no sensor modality (observation keys "
                           "%s): training one `state` expert.", list(self.input_features or {}))
            wanted = ["state"]
        return [ExpertSpec(name=m, modality=m, input_keys=modality_keys(m, self.input_features)) for m in wanted]

    def validate_features(self) -> None:
        """Check features, experts and arm layout; fill in default experts and keys. Raises ValueError naming the
        problem (missing observation key, wrong shape, unknown modality, bad arm partition)."""
        if self.action_feature is None:
            raise ValueError(f"HemiDiff needs an `{ACTION}` output feature; got {list(self.output_features or {})}.")
        if len(self.action_feature.shape) != 1:
            raise ValueError(f"`{ACTION}` must be a vector, got shape {tuple(self.action_feature.shape)}.")
        if self.robot_state_feature is None:
            raise ValueError(
                f"HemiDiff needs `{OBS_STATE}` (every expert is conditioned on proprioception); "
                f"got input features {list(self.input_features or {})}."
            )
        self._validate_arm_dims()
        self._validate_coordination_dims()
        if self.feature_concat and self.experts and any(not table_row(s.modality).combines_sensors
                                                         for s in self.experts):
            raise ValueError("`feature_concat=true` builds one concat expert: leave `experts` empty.")
        if not self.experts:
            self.experts = self.derive_experts()
        if self.train_experts:
            unknown = [m for m in self.train_experts if m not in {x for s in self.experts for x in (s.name, s.modality)}]
            if unknown:
                raise ValueError(f"`train_experts` names unknown experts {unknown}; experts are "
                                 f"{[s.name for s in self.experts]}; {self._describe_inputs()}.")
            self.experts = [s for s in self.experts if s.name in self.train_experts or s.modality in self.train_experts]
        names = [s.name for s in self.experts]
        if len(set(names)) != len(names) or "router" in names:
            raise ValueError(f"Expert names must be unique and not 'router', got {names}.")
        for spec in self.experts:
            self._validate_expert(spec)
        known = set(names) | {s.modality for s in self.experts}
        unknown = [m for m in self.disabled_modalities if m not in known]
        if unknown:
            raise ValueError(
                f"`disabled_modalities` names unknown experts {unknown}; experts are {names}; "
                f"{self._describe_inputs()}."
            )
        check_corruptions(self.router_corruptions, list(keys_by_modality(self.experts, self.input_features)),
                          self.train_router_only)
        if self.router_mode == "fixed" and len(self.router_fixed_weights) not in (len(names), 2 * len(names)):
            raise ValueError(
                f"router_mode=fixed needs {len(names)} or {2 * len(names)} `router_fixed_weights` "
                f"for experts {names}, got {len(self.router_fixed_weights)}."
            )

    def _validate_arm_dims(self) -> None:
        """The arms' dims partition the action dims, each arm non-empty (one kinematic chain per arm)."""
        dim = self.action_dim
        left, right = list(self.left_arm_dims), list(self.right_arm_dims)
        flags = "--policy.left_arm_dims and --policy.right_arm_dims"
        if set(left) & set(right):
            raise ValueError(f"`left_arm_dims` and `right_arm_dims` overlap on {sorted(set(left) & set(right))}: "
                             f"set {flags} so that each action dim belongs to one arm.")
        if sorted(left + right) != list(range(dim)):
            half = dim // 2
            raise ValueError(
                f"`left_arm_dims` {left} and `right_arm_dims` {right} must partition the {dim} action dimensions "
                f"(grippers included): set {flags} to each arm's dims, e.g. --policy.left_arm_dims="
                f"{_cli_list(range(half))} --policy.right_arm_dims={_cli_list(range(half, dim))}."
            )
        for name, dims in (("left", left), ("right", right)):
            if not dims:
                raise ValueError(
                    f"`{name}_arm_dims` is empty: HemiDiff needs two arms, each with its own kinematic chain in the "
                    f"robot description; set {flags} to one non-empty group of the {dim} action dims per arm."
                )

    def _validate_coordination_dims(self) -> None:
        for name, dims, arm in (("left", self.left_arm_joint_dims, self.left_arm_dims),
                                ("right", self.right_arm_joint_dims, self.right_arm_dims)):
            if not set(dims) <= set(arm):
                raise ValueError(
                    f"`{name}_arm_joint_dims` {list(dims)} must lie in `{name}_arm_dims` {list(arm)}: set "
                    f"--policy.{name}_arm_joint_dims to that arm's joint dims, base to TCP of `{name}_arm_chain`."
                )

    def _validate_expert(self, spec: ExpertSpec) -> None:
        features = self.input_features or {}
        _check_modality(spec)
        if not table_row(spec.modality).reads_keys:
            spec.input_keys = []
            return
        if not spec.input_keys:
            spec.input_keys = modality_keys(spec.modality, features)
        if not spec.input_keys:
            raise ValueError(
                f"Expert {spec.name!r} ({spec.modality}) has no input: missing observation key "
                f"{expected_key(spec.modality)} (input features: {list(features)})."
            )
        for key in spec.input_keys:
            if key not in features:
                raise ValueError(f"Expert {spec.name!r}: missing observation key {key!r}; {self._describe_inputs()}.")
            check_feature_shape(key, features[key], key_modality(spec.modality, key, features))
        if table_row(spec.modality).visual:
            shapes = {tuple(features[k].shape) for k in spec.input_keys}
            if len(shapes) > 1:
                raise ValueError(f"Expert {spec.name!r}: all cameras must share one shape, got {sorted(shapes)}.")


def _check_modality(spec: ExpertSpec) -> None:
    if spec.modality not in MODALITIES:
        raise ValueError(f"Expert {spec.name!r}: unknown modality {spec.modality!r}; known: {MODALITIES}.")


def _cli_list(values) -> str:
    """A list of ints as a command-line value, e.g. `[0,1,2]`."""
    return "[" + ",".join(map(str, values)) + "]"
