"""FORGE's two networks (Sec. 3.3, Eq. 2 and 5; Appx. A.3): System 2 (KeypointFlow) flows the keypoint
plan, System 1 (ActionFlow) flows the action chunk, each a conditional flow-matching velocity field on
an image encoder and small MLP encoders. Stateless apart from their weights; ForgePolicy feeds them."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from .configuration_forge import ForgeConfig
from .flow_matching import VelocityMLP, flow_matching_loss, integrate


class ImageEncoder(nn.Module):
    """(B, 3, H, W) in [0, 1] -> (B, dim). A small conv net by default (no download); resnet18 optional."""

    def __init__(self, cfg: ForgeConfig):
        super().__init__()
        if cfg.vision_backbone == "resnet18":
            import torchvision

            net = torchvision.models.resnet18(weights=cfg.pretrained_backbone_weights)
            net.fc = nn.Identity()
            self.body, width = net, 512
            self.register_buffer("mean", torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1), persistent=False)
            self.register_buffer("std", torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1), persistent=False)
        else:
            def block(i, o, k):
                return [nn.Conv2d(i, o, k, stride=2, padding=k // 2), nn.GroupNorm(8, o), nn.SiLU()]

            self.body = nn.Sequential(*block(3, 32, 5), *block(32, 64, 3), *block(64, 128, 3), *block(128, 128, 3),
                                      nn.AdaptiveAvgPool2d(4), nn.Flatten())
            width = 128 * 16
            self.register_buffer("mean", torch.full((1, 3, 1, 1), 0.5), persistent=False)
            self.register_buffer("std", torch.full((1, 3, 1, 1), 0.25), persistent=False)
        self.proj = nn.Sequential(nn.Linear(width, cfg.image_feature_dim), nn.LayerNorm(cfg.image_feature_dim))

    def forward(self, image: Tensor) -> Tensor:
        return self.proj(self.body((image - self.mean) / self.std))


def mlp(i: int, o: int, hidden: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(i, hidden), nn.SiLU(), nn.Linear(hidden, o), nn.LayerNorm(o))


class KeypointFlow(nn.Module):
    """System 2, the keypoint motion predictor pi_sys2(X_{t:t+H} | o_t, x_t) (Eq. 2).

    Conditioned on the current image and the keypoint history (E_kp on the flattened points). Keypoints
    in and out are normalised to [-1, 1] by the image size; what the flow itself generates is, with
    `keypoint_coords="displacement"` (the default), the motion from the current keypoints in units of
    the data's motion scale, (X_{t+1:t+H} - x_t) / sigma, and with "absolute" (version-1 checkpoints) the
    normalised keypoints themselves. The same Eq. 2 in shifted, scaled coordinates: absolute keypoints
    spread ~5x more than an 8-step motion, so the flow would first have to learn to copy x_t to a pixel."""

    def __init__(self, cfg: ForgeConfig):
        super().__init__()
        self.cfg = cfg
        k, h = len(cfg.track_indices), cfg.horizon  # K tracked points (all 7; the 5 tool points for atm)
        self.image = ImageEncoder(cfg)
        steps = 1 if cfg.keypoint_history == "current" else cfg.n_obs_steps
        self.kp_encoder = mlp(steps * k * 2, cfg.keypoint_feature_dim, cfg.hidden_dim)  # E_kp
        self.velocity = VelocityMLP((h, k, 2), cfg.image_feature_dim + cfg.keypoint_feature_dim, cfg.hidden_dim,
                                    cfg.num_blocks, cfg.time_embed_dim)

    def kp_input(self, kp_hist: Tensor) -> Tensor:
        """What E_kp reads (B, n_obs * K * 2) of kp_hist (B, n_obs, K, 2) normalised: with
        keypoint_history="relative" the earlier steps as offsets from x_t in motion units, then x_t; with
        "current" x_t alone (B, K * 2)."""
        if self.cfg.keypoint_history == "current":
            return kp_hist[:, -1].flatten(1)
        if self.cfg.keypoint_history == "relative" and kp_hist.shape[1] > 1:
            current = kp_hist[:, -1:]
            kp_hist = torch.cat([(kp_hist[:, :-1] - current) / self._scale(), current], dim=1)
        return kp_hist.flatten(1)

    def condition(self, image: Tensor, kp_hist: Tensor) -> Tensor:
        """image (B, 3, H, W); kp_hist (B, n_obs, K, 2) normalised -> (B, cond_dim)."""
        return torch.cat([self.image(image), self.kp_encoder(self.kp_input(kp_hist))], dim=-1)

    def _scale(self) -> float:
        if self.cfg.keypoint_motion_scale is None:
            raise ValueError("policy.keypoint_motion_scale is unset: it is computed from the training dataset at a "
                             "fresh training (lerobot-train); outside lerobot-train set it, e.g. with "
                             "motion_scale_from_dataset(root)")
        return float(self.cfg.keypoint_motion_scale)

    def to_flow(self, future: Tensor, current: Tensor) -> Tensor:
        """Normalised future keypoints (B, H, K, 2) -> the coordinates the flow generates."""
        if self.cfg.displacement:
            return (future - current[:, None]) / self._scale()
        return future

    def from_flow(self, x: Tensor, current: Tensor) -> Tensor:
        """The flow's sample -> normalised future keypoints (B, H, K, 2); current (B, K, 2) normalised."""
        if self.cfg.displacement:
            return current[:, None] + self._scale() * x
        return x

    def loss(self, image: Tensor, kp_hist: Tensor, future: Tensor, mask: Tensor | None, reduction: str = "mean") -> Tensor:
        cond = self.condition(image, kp_hist)
        target = self.to_flow(future, kp_hist[:, -1])
        return flow_matching_loss(lambda x, t: self.velocity(x, t, cond), target, mask, reduction=reduction)

    @property
    def sample_shape(self) -> tuple[int, int, int]:
        return self.cfg.horizon, len(self.cfg.track_indices), 2

    def sample_from(self, cond: Tensor, current: Tensor, generator: torch.Generator | None = None) -> Tensor:
        """A plan (B, H, K, 2), normalised, from a computed condition (B, cond_dim) and x_t (B, K, 2)."""
        shape = (cond.shape[0], *self.sample_shape)
        x = integrate(lambda x, t: self.velocity(x, t, cond), shape, self.inference_steps,
                      self.cfg.integrator, cond.device, generator)
        return self.from_flow(x, current)

    @property
    def inference_steps(self) -> int:
        """The plan's integration steps: keypoint_inference_steps, else System 1's num_inference_steps."""
        return self.cfg.keypoint_inference_steps or self.cfg.num_inference_steps

    def sample(self, image: Tensor, kp_hist: Tensor, generator: torch.Generator | None = None) -> Tensor:
        """A plan (B, H, K, 2), normalised: one sample of Eq. 2 for the current image and history."""
        return self.sample_from(self.condition(image, kp_hist), kp_hist[:, -1], generator)


def plan_dim(cfg: ForgeConfig) -> int:
    """Length of System 1's flat keypoint condition (see ActionFlow)."""
    if cfg.variant in ("fm", "fm_affordance"):
        return 2 * 2 + (cfg.num_keypoints * 2 if cfg.fm_current_keypoints else 0)
    steps = cfg.horizon + (1 if cfg.condition_current_keypoints else 0)
    return steps * len(cfg.track_indices) * 2 + (2 * 2 if cfg.uses_env_state else 0)


class ActionFlow(nn.Module):
    """System 1, the grounded execution policy pi_sys1(A_{t:t+H} | o_t, q_t, X~_{t:t+H}) (Eq. 5).

    The keypoint condition (`plan`, flat) by variant: forge and gt_keypoints [x_t, plan] (the current
    keypoints, then the (B, H, K, 2) plan as its motion from x_t in displacement coordinates) and the
    initial hitting and target points (`observation.environment_state`), or with
    condition_current_keypoints / condition_initial_points off the plan alone; atm the tool points'
    tracks likewise, always with the initial points; fm and fm_affordance those initial points only:
    every method gets the image, state and the initial hitting and target points (Sec. 4.1); fm with
    fm_current_keypoints x_t besides. fm_affordance adds E_aff(I_aff), a time-invariant image feature (Appx. A).
    With action_use_image=false there is no image encoder: state and keypoints alone."""

    def __init__(self, cfg: ForgeConfig):
        super().__init__()
        self.cfg = cfg
        self.image = ImageEncoder(cfg) if cfg.action_use_image else None
        self.state = mlp(cfg.n_obs_steps * cfg.state_dim, cfg.hidden_dim // 2, cfg.hidden_dim) if cfg.state_dim else None
        self.plan = mlp(plan_dim(cfg), cfg.keypoint_feature_dim, cfg.hidden_dim)
        self.affordance = ImageEncoder(cfg) if cfg.variant == "fm_affordance" else None  # E_aff
        cond = cfg.keypoint_feature_dim + (cfg.hidden_dim // 2 if cfg.state_dim else 0)
        cond += cfg.image_feature_dim if self.image is not None else 0
        cond += cfg.image_feature_dim if self.affordance is not None else 0
        self.velocity = VelocityMLP((cfg.chunk_size, cfg.action_dim), cond, cfg.hidden_dim, cfg.num_blocks,
                                    cfg.time_embed_dim)

    def condition(self, image: Tensor, state_hist: Tensor | None, plan: Tensor,
                  affordance: Tensor | None = None) -> Tensor:
        parts = [self.plan(plan.flatten(1))]
        if self.image is not None:
            parts.insert(0, self.image(image))
        if self.state is not None:
            parts.append(self.state(state_hist.flatten(1)))
        if self.affordance is not None:
            parts.append(self.affordance(affordance))
        return torch.cat(parts, dim=-1)

    def loss(self, cond: Tensor, actions: Tensor, mask: Tensor | None, reduction: str = "mean") -> Tensor:
        return flow_matching_loss(lambda x, t: self.velocity(x, t, cond), actions, mask, reduction=reduction)

    def sample(self, cond: Tensor, generator: torch.Generator | None = None) -> Tensor:
        shape = (cond.shape[0], self.cfg.chunk_size, self.cfg.action_dim)
        return integrate(lambda x, t: self.velocity(x, t, cond), shape, self.cfg.num_inference_steps,
                         self.cfg.integrator, cond.device, generator)
