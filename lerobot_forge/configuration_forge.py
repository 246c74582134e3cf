"""Configuration of the `forge` policy (FORGE, Sec. 3.3, Appx. A.3).

    lerobot-train --policy.type=forge --policy.stage=keypoints ...                         # stage 1: System 2
    lerobot-train --policy.type=forge --policy.stage=actions \\
                  --policy.keypoint_model_path=<stage-1 .../pretrained_model> ...           # stage 2: System 1
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs.policies import PreTrainedConfig
from lerobot.configs.types import FeatureType, NormalizationMode, PolicyFeature
from lerobot.optim.optimizers import AdamWConfig
from lerobot.optim.schedulers import CosineDecayWithWarmupSchedulerConfig

from .spec import (
    CONFIG_VERSION,
    HORIZON,
    N_KEYPOINTS,
    OBS_ENV_STATE,
    OBS_KEYPOINTS,
    OBS_KEYPOINTS_FUTURE,
    OBS_KEYPOINTS_VISIBLE,
    OBS_STATE,
)


class ForgeConfigError(Exception):
    """A --policy.* value the policy cannot run with; the message names the field, the value and the fix.
    Not a ValueError on purpose: LeRobot's config parser (draccus) replaces a ValueError raised while it
    builds a config by "Couldn't instantiate class ForgeConfig", so the message would never reach the user
    of lerobot-train or lerobot-eval; any other exception it prints."""


STAGES = ("keypoints", "actions")
PERTURB_MODES = ("independent", "drift")
VARIANTS = ("forge", "fm", "gt_keypoints", "atm", "fm_affordance")
TOOL_POINTS_FIRST = 2  # keypoints[2:] are the tool points (mask + farthest-point sampling); 0, 1 hitting, target
KEYPOINT_COORDS = ("displacement", "absolute")
KEYPOINT_HISTORY = ("relative", "absolute", "current")
# what a version-1 config.json meant by the fields version 2 added (from_pretrained restores these)
LEGACY_V1 = {"keypoint_coords": "absolute", "condition_initial_points": False}


@PreTrainedConfig.register_subclass("forge")
@dataclass
class ForgeConfig(PreTrainedConfig):
    """FORGE: System 2 (`KeypointFlow`, keypoint motion predictor) and System 1 (`ActionFlow`, grounded
    execution policy), both conditional flow matching. Variants of the same policy:
    `forge` (two systems), `fm` (end-to-end flow matching on image, state and the initial hitting and
    target points, `observation.environment_state`: the paper's FM baseline), `gt_keypoints` (System 1
    conditioned on ground-truth future keypoints: the paper's pre-extracted keypoint trajectories,
    Tab. 2), `atm` (ATM-style: a function-agnostic track predictor, System 2 on the 5 tool points only,
    none of them the hitting or target point, and System 1 on those tracks plus
    `observation.environment_state`; docs/benchmark.md says how it departs from ATM) and
    `fm_affordance` (`fm` plus a per-tool affordance image through its own encoder, Appx. A)."""

    # LeRobot's default (True) makes every lerobot-train command need a Hub repo: opt in with
    # --policy.push_to_hub=true --policy.repo_id=USER/NAME
    push_to_hub: bool = False
    stage: str = "keypoints"  # "keypoints": train System 2; "actions": train System 1 with System 2 frozen
    variant: str = "forge"  # "forge" | "fm" | "gt_keypoints" | "atm" | "fm_affordance"
    keypoint_model_path: str | None = None  # stage-1 pretrained_model folder (stage=actions, variant forge or atm)
    # System 2's coordinates (docs/policy.md, "Displacement coordinates"): "displacement" flows the motion
    # (X_{t+1:t+H} - x_t) / keypoint_motion_scale, "absolute" the keypoints themselves scaled to [-1, 1]
    # (checkpoints saved before config_version 2). A stage-2 run takes its System 2's choice.
    keypoint_coords: str = "displacement"
    # sigma of the displacement coordinates, normalised units (pixels / (image side / 2)): the RMS of the
    # training data's X_{t+h} - x_t, computed from the dataset at a fresh training and saved in config.json
    keypoint_motion_scale: float | None = None
    # what System 2's keypoint encoder E_kp reads of the history: "absolute", the normalised points of every
    # step (the default, and what checkpoints without this field read); "relative", x_t and each earlier
    # step's offset from it in motion units, (x_{t-k} - x_t) / keypoint_motion_scale (absolute points spread
    # ~5x more than a step's motion: the motion the history shows is a small difference of large inputs);
    # "current", x_t alone (Eq. 2 as written: pi(X | o_t, x_t)), so that the motion so far must be read
    # from the image, not extrapolated from the points. System 1 keeps its n_obs_steps history either way
    keypoint_history: str = "absolute"
    # System 2's training only: every sample's image and all its keypoints (history and future) moved by one
    # random whole-pixel offset in [-N, N] (the image edge-padded; DP's random crop with the points moved
    # along), so the image encoder cannot tell an episode by where things are to the pixel; 0: off.
    # Displacement targets are unchanged by it. Nothing at inference.
    keypoint_shift_augment: int = 0
    # System 1's keypoint condition starts at the current step, [x_t, X^_{t+1:t+H}] (Eq. 5's X_{t:t+H}),
    # instead of the plan X^_{t+1:t+H} alone (variants forge, atm, gt_keypoints); with displacement
    # coordinates the plan enters as its motion from x_t, (X^ - x_t) / keypoint_motion_scale. On by
    # default, with condition_initial_points: at 8000 steps, three training seeds on one System 2, this
    # condition beat the plan alone on unseen tools (docs/policy.md, "System 1's default condition");
    # false for both is the plan alone (the benchmark's `forge` row, the default before 2026-12-24)
    condition_current_keypoints: bool = True
    # forge and gt_keypoints: System 1 is also told the initial hitting and target points
    # (observation.environment_state), as every baseline is (Sec. 4.1); atm always is
    condition_initial_points: bool = True
    # what a checkpoint's config.json was written by: 2 added keypoint_coords and condition_initial_points;
    # a config.json without it (version 1) is read with the old defaults (absolute, plan only, no initial points)
    config_version: int = CONFIG_VERSION
    # fm_affordance: a folder with index.json ({task string: PNG file}) and one affordance image per tool
    # (`python -m forge_datasets.affordance --out DIR` renders ToolHit's 7); read once at training, the
    # images are then saved in the checkpoint, so a trained policy needs nothing but its own folder
    affordance_dir: str | None = None
    affordance_tasks: list[str] = field(default_factory=list)  # filled from affordance_dir: row i = image i
    affordance_size: int = 64  # affordance images are resized to this square size, pixels

    n_obs_steps: int = 8  # history horizon (control steps) of state and keypoints; the image is the current one
    # training with n_obs_steps > 1: the policy reads the state and keypoint history from the training
    # dataset's own table by each sample's index (lerobot_forge/history.py) and asks LeRobot for no
    # observation window, which would decode n_obs_steps video frames per sample for a current-only image
    history_from_index: bool = True
    horizon: int = HORIZON  # H: predicted keypoint trajectory length (steps)
    num_keypoints: int = N_KEYPOINTS  # K: hitting point, target point, 5 tool keypoints
    chunk_size: int = 8  # action chunk length (steps)
    n_action_steps: int = 8  # actions executed per chunk (<= chunk_size)

    vision_backbone: str = "cnn"  # "cnn" (small conv net, trains from scratch) or "resnet18"
    pretrained_backbone_weights: str | None = None  # torchvision weights for resnet18; None = offline, no download
    image_feature_dim: int = 128  # image embedding size
    keypoint_feature_dim: int = 128  # E_kp output size
    hidden_dim: int = 256  # width of the velocity networks
    num_blocks: int = 3  # residual MLP blocks per velocity network
    time_embed_dim: int = 64  # sinusoidal embedding of the flow time tau

    num_inference_steps: int = 10  # System 1's integration steps from noise (tau = 0) to data (tau = 1)
    # System 2's integration steps of its plan (docs/policy.md, "How System 2 samples"): one Euler step lands
    # on the network's estimate of the mean future, closer to the recorded one than a many-step draw
    # (benchmarks/planner_sampling.py). None: num_inference_steps, what a checkpoint saved without this field used
    keypoint_inference_steps: int | None = 1
    integrator: str = "euler"  # "euler" | "midpoint"
    # stage 2: System 2 is frozen and in eval mode, so its condition (image and keypoint encoders) of a
    # frame never changes: it is computed once per frame (cached by the frame's dataset index, checked
    # against the image) and a fresh plan is sampled from it at every visit, the paper's semantics
    cache_system2_condition: bool = True
    # stage 2, the old shortcut: a sampled plan serves its frame this many more times before it is
    # resampled (0, the default: a fresh sample at every visit). Kept for checkpoints that set it
    plan_cache_reuse: int = 0
    perturb_prob: float = 0.5  # probability that a predicted keypoint is shifted in stage-2 training (Sec. 3.3)
    perturb_min_px: float = 1.0  # shift magnitude range, pixels
    perturb_max_px: float = 5.0
    # how that shift is laid over the plan's H steps: "independent", a fresh draw for every point and step
    # (Sec. 3.3 as written); "drift", one draw per point that grows linearly to its full size at step H, as
    # a planner's error does (System 2's errors are correlated over steps: it extrapolates a wrong motion)
    perturb_mode: str = "independent"
    # System 1's training only: its image and every keypoint it is told (x_t, the plan, the initial points)
    # moved by one random whole-pixel offset in [-N, N], as keypoint_shift_augment does for System 2; the
    # plan's motion from x_t is unchanged by it. 0: off. Nothing at inference.
    action_shift_augment: int = 0
    # System 1 reads the camera image (true) or acts on state and keypoints alone (false: the keypoints carry
    # the tool's geometry, the image its identity). Keypoint variants only (forge, atm, gt_keypoints).
    action_use_image: bool = True
    # variant fm: also tell FM the current keypoints x_t (observation.keypoints), as FORGE's System 1 is
    # told them: the control that separates the plan from x_t
    fm_current_keypoints: bool = False

    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.IDENTITY,  # images in [0, 1]; the encoder standardises them
            "STATE": NormalizationMode.MEAN_STD,  # observation.state only: keypoints are scaled by the image size
            "ACTION": NormalizationMode.MEAN_STD,
        }
    )

    optimizer_lr: float = 3e-4  # AdamW learning rate
    optimizer_weight_decay: float = 1e-6
    optimizer_grad_clip_norm: float = 10.0
    scheduler_warmup_steps: int = 500  # linear warm-up, steps
    scheduler_decay_steps: int = 120_000  # cosine decay length: set it to the stage's --steps (the presets do:
    # paper 240k stage 1, 120k stage 2); a run shorter than it is rescaled by LeRobot
    scheduler_decay_lr: float = 1e-5

    def __post_init__(self):
        super().__post_init__()
        if self.stage not in STAGES:
            raise ForgeConfigError(f"policy.stage={self.stage!r}: choose one of {STAGES}")
        if self.variant not in VARIANTS:
            raise ForgeConfigError(f"policy.variant={self.variant!r}: choose one of {VARIANTS}")
        if not self.has_system2 and self.stage == "keypoints":
            raise ForgeConfigError(f"policy.variant={self.variant} has no System 2: train it with --policy.stage=actions")
        if self.stage == "actions" and self.has_system2 and not self.keypoint_model_path and not self.pretrained_path:
            raise ForgeConfigError(
                f"policy.stage=actions --policy.variant={self.variant} needs the frozen System 2: set "
                f"--policy.keypoint_model_path to the stage-1 (--policy.variant={self.variant}) run's "
                "checkpoints/last/pretrained_model"
            )
        if self.variant == "fm_affordance" and not self.affordance_dir and not self.affordance_tasks:
            raise ForgeConfigError("policy.variant=fm_affordance needs the affordance images: set --policy.affordance_dir "
                             "(render ToolHit's with: python -m forge_datasets.affordance --out DIR)")
        if self.keypoint_coords not in KEYPOINT_COORDS:
            raise ForgeConfigError(f"policy.keypoint_coords={self.keypoint_coords!r}: choose one of {KEYPOINT_COORDS}")
        if self.keypoint_history not in KEYPOINT_HISTORY:
            raise ForgeConfigError(f"policy.keypoint_history={self.keypoint_history!r}: choose one of {KEYPOINT_HISTORY}")
        if self.keypoint_motion_scale is not None and not self.keypoint_motion_scale > 0:
            raise ForgeConfigError(f"policy.keypoint_motion_scale must be > 0 (normalised units), got {self.keypoint_motion_scale}")
        if self.keypoint_shift_augment < 0:
            raise ForgeConfigError(f"policy.keypoint_shift_augment must be >= 0 pixels (0: off), got {self.keypoint_shift_augment}")
        if self.plan_cache_reuse < 0:
            raise ForgeConfigError(f"policy.plan_cache_reuse must be >= 0 (0: no cache), got {self.plan_cache_reuse}")
        if self.affordance_size < 8:
            raise ForgeConfigError(f"policy.affordance_size must be >= 8 pixels, got {self.affordance_size}")
        for name in ("n_obs_steps", "horizon", "num_keypoints", "chunk_size", "n_action_steps", "num_inference_steps"):
            if getattr(self, name) < 1:
                raise ForgeConfigError(f"policy.{name} must be >= 1, got {getattr(self, name)}")
        if self.keypoint_inference_steps is not None and self.keypoint_inference_steps < 1:
            raise ForgeConfigError(f"policy.keypoint_inference_steps must be >= 1 (or unset: policy.num_inference_steps), "
                             f"got {self.keypoint_inference_steps}")
        if self.n_action_steps > self.chunk_size:
            raise ForgeConfigError(f"policy.n_action_steps ({self.n_action_steps}) must be <= policy.chunk_size ({self.chunk_size})")
        if self.integrator not in ("euler", "midpoint"):
            raise ForgeConfigError(f"policy.integrator={self.integrator!r}: choose 'euler' or 'midpoint'")
        if self.vision_backbone not in ("cnn", "resnet18"):
            raise ForgeConfigError(f"policy.vision_backbone={self.vision_backbone!r}: choose 'cnn' or 'resnet18'")
        if self.perturb_mode not in PERTURB_MODES:
            raise ForgeConfigError(f"policy.perturb_mode={self.perturb_mode!r}: choose one of {PERTURB_MODES}")
        if self.action_shift_augment < 0:
            raise ForgeConfigError(f"policy.action_shift_augment must be >= 0 pixels (0: off), got {self.action_shift_augment}")
        if not self.action_use_image and self.variant not in ("forge", "atm", "gt_keypoints"):
            raise ForgeConfigError(f"policy.action_use_image=false leaves --policy.variant={self.variant} no view of the tool: "
                             "use it with variant forge, atm or gt_keypoints")
        if self.fm_current_keypoints and self.variant not in ("fm", "fm_affordance"):
            raise ForgeConfigError(f"policy.fm_current_keypoints is FM's x_t input; --policy.variant={self.variant} has "
                             "policy.condition_current_keypoints instead")
        if not 0.0 <= self.perturb_prob <= 1.0 or not 0.0 <= self.perturb_min_px <= self.perturb_max_px:
            raise ForgeConfigError("policy.perturb_prob must be in [0, 1] and 0 <= policy.perturb_min_px <= policy.perturb_max_px")

    # ------------------------------------------------------------------ LeRobot hooks
    def get_optimizer_preset(self) -> AdamWConfig:
        return AdamWConfig(lr=self.optimizer_lr, weight_decay=self.optimizer_weight_decay,
                           grad_clip_norm=self.optimizer_grad_clip_norm)

    def get_scheduler_preset(self) -> CosineDecayWithWarmupSchedulerConfig:
        return CosineDecayWithWarmupSchedulerConfig(
            num_warmup_steps=self.scheduler_warmup_steps, num_decay_steps=self.scheduler_decay_steps,
            peak_lr=self.optimizer_lr, decay_lr=self.scheduler_decay_lr,
        )

    def validate_features(self) -> None:
        # The keypoint features are pixels the model scales itself (by the image size). LeRobot types every
        # non-image observation STATE, and lerobot-train, when it starts from a checkpoint (--resume, or a
        # pretrained policy), rebuilds the normaliser over every input feature: a STATE-typed keypoint
        # would then be standardised and read as pixels. Typed ENV (no entry in normalization_mapping)
        # they stay pixels whichever way the normaliser is built.
        for key in (OBS_KEYPOINTS, OBS_KEYPOINTS_FUTURE, OBS_KEYPOINTS_VISIBLE):
            ft = self.input_features.get(key)
            if ft is not None and ft.type is FeatureType.STATE:
                self.input_features[key] = PolicyFeature(FeatureType.ENV, ft.shape)
        if not self.image_features:
            raise ValueError("forge needs a camera image among the inputs (observation.images.*)")
        kp = self.input_features.get(OBS_KEYPOINTS)
        if kp is None and (self.variant not in ("fm", "fm_affordance") or self.fm_current_keypoints):
            raise ValueError(
                f"the dataset has no {OBS_KEYPOINTS}: build it with forge-build-sim or forge-convert-real "
                "(which add the keypoint features), or train --policy.variant=fm"
            )
        # keypoints are stored flat with names, (2K,) (LeRobot's convention); (K, 2) is accepted too
        k = self.num_keypoints
        if kp is not None and tuple(kp.shape) not in ((2 * k,), (k, 2)):
            n = kp.shape[0] // 2 if len(kp.shape) == 1 else kp.shape[0]
            raise ValueError(
                f"{OBS_KEYPOINTS} has shape {tuple(kp.shape)} but --policy.num_keypoints={k}: set --policy.num_keypoints={n}"
            )
        if self.uses_env_state and self.stage == "actions":
            env = self.input_features.get(OBS_ENV_STATE)
            if env is None or tuple(env.shape) != (4,):
                raise ValueError(
                    f"--policy.variant={self.variant} conditions on {OBS_ENV_STATE} (the initial hitting and target points, 4 "
                    f"pixels), which the dataset {'lacks' if env is None else f'has with shape {tuple(env.shape)}'}: "
                    "rebuild it with this forge-build-sim"
                )
        future = self.input_features.get(OBS_KEYPOINTS_FUTURE)
        needs_future = self.stage == "keypoints" or self.variant == "gt_keypoints"
        if needs_future and future is None:
            raise ValueError(f"--policy.stage={self.stage} --policy.variant={self.variant} trains on "
                             f"{OBS_KEYPOINTS_FUTURE}, which the dataset lacks: build it with forge-build-sim")
        if future is not None:
            steps = future.shape[0] // (2 * k) if len(future.shape) == 1 else future.shape[0]
            if steps != self.horizon or tuple(future.shape) not in ((self.horizon * k * 2,), (self.horizon, k, 2)):
                raise ValueError(f"{OBS_KEYPOINTS_FUTURE} has shape {tuple(future.shape)}, {steps} steps of "
                                 f"{k} keypoints, but --policy.horizon={self.horizon}: set --policy.horizon={steps}")
        if self.stage == "actions" and self.action_feature is None:
            raise ValueError("--policy.stage=actions needs an 'action' feature in the dataset")

    @property
    def has_system2(self) -> bool:
        """forge and atm predict keypoint tracks with a trained System 2."""
        return self.variant in ("forge", "atm")

    @property
    def uses_env_state(self) -> bool:
        """Whether System 1 is told the initial hitting and target points (observation.environment_state):
        the baselines always, forge and gt_keypoints with condition_initial_points."""
        if self.variant in ("forge", "gt_keypoints"):
            return self.condition_initial_points
        return True

    @property
    def displacement(self) -> bool:
        """System 2 (and System 1's view of the plan next to x_t) in displacement coordinates."""
        return self.keypoint_coords == "displacement"

    @property
    def needs_motion_scale(self) -> bool:
        """System 2 uses keypoint_motion_scale: displacement coordinates or a relative history."""
        return self.displacement or (self.keypoint_history == "relative" and self.n_obs_steps > 1)

    @property
    def track_indices(self) -> list[int]:
        """The keypoints System 2 predicts and System 1 is conditioned on: all K, or for atm only the
        tool points (no hitting, no target point: a function-agnostic track set)."""
        first = TOOL_POINTS_FIRST if self.variant == "atm" else 0
        return list(range(first, self.num_keypoints))

    @property
    def image_key(self) -> str:
        return next(iter(self.image_features))

    @property
    def image_size(self) -> tuple[int, int]:
        """(height, width) of the camera image, pixels: the keypoints' coordinate frame."""
        shape = self.image_features[self.image_key].shape
        return int(shape[1]), int(shape[2])

    @property
    def state_dim(self) -> int:
        ft = self.input_features.get(OBS_STATE)
        return int(ft.shape[0]) if ft is not None else 0

    @property
    def action_dim(self) -> int:
        return int(self.action_feature.shape[0]) if self.action_feature is not None else 0

    @property
    def observation_delta_indices(self) -> list[int] | None:
        # None with no history: LeRobot then reads each observation from the sample's own row. A window,
        # even [0], is one query per observation key, and each query formats every column of its rows
        # (datasets' Column under LeRobot's custom transform): 3-4x slower loading (docs/policy.md)
        if self.n_obs_steps == 1 or self.history_from_index:
            return None
        return list(range(1 - self.n_obs_steps, 1))

    @property
    def action_delta_indices(self) -> list[int] | None:
        return list(range(self.chunk_size)) if self.stage == "actions" else None

    @property
    def reward_delta_indices(self) -> None:
        return None

