"""The `forge` policy: System 2 (KeypointFlow) predicts the keypoint plan, System 1 (ActionFlow) grounds it.

FORGE, Sec. 3.3 (Eq. 1-5) and Appx. A.3. Shapes: keypoints (B, K, 2) pixels, x right, y down; a keypoint
trajectory (B, H, K, 2); an action chunk (B, chunk, action_dim). Inside the networks keypoints are
scaled by the image size to [-1, 1] (a fixed map, so stage 1 and stage 2 agree whatever their
datasets' statistics); state and actions are standardised by LeRobot's processors.

ForgePolicy wires LeRobot's interface to the parts, as ACTPolicy does: the networks (networks.py),
what it loads besides its weights (loading.py), stage 2's System 2 caches (plan_cache.py), its model
card (model_card.py), and the observation history (the queues here, or history.py's table in training).
"""

from __future__ import annotations

from collections import deque
from pathlib import Path

import torch
from lerobot.configs.types import NormalizationMode
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import ACTION, OBS_STATE
from torch import Tensor

from .augment import shift_augment, shift_image
from .configuration_forge import ForgeConfig
from .history import HistoryTable
from .loading import (
    affordance_images,
    affordance_of,
    load_keypoint_model,
    motion_scale_from_dataset,
    saved_config_json,
    upgrade_legacy_config,
)
from .model_card import forge_model_card
from .networks import ActionFlow, KeypointFlow
from .plan_cache import PlanCache, System2ConditionCache
from .spec import KEYPOINTS_FUTURE_IS_PAD, OBS_ENV_STATE, OBS_KEYPOINTS, OBS_KEYPOINTS_FUTURE

# names other modules import from here (the policy's public surface before the split)
__all__ = ["ActionFlow", "ForgePolicy", "KeypointFlow", "motion_scale_from_dataset"]


class ForgePolicy(PreTrainedPolicy):
    """FORGE (Functional Reasoning and Grounded Execution) as a LeRobot policy."""

    config_class = ForgeConfig
    name = "forge"

    @classmethod
    def from_pretrained(cls, pretrained_name_or_path, *, config: ForgeConfig | None = None, **kwargs):
        """LeRobot's from_pretrained; the policy is built from its own folder alone (System 2 included).
        A config.json written before config_version 2 is read with that version's meaning of the fields
        version 2 added (absolute coordinates, no initial points), so an old checkpoint acts as before."""
        hub = {k: kwargs[k] for k in ("force_download", "resume_download", "proxies", "token", "cache_dir",
                                      "local_files_only", "revision") if k in kwargs}
        if config is None:
            config = ForgeConfig.from_pretrained(pretrained_name_or_path, **hub)
        upgrade_legacy_config(config, saved_config_json(pretrained_name_or_path, hub))
        # LeRobot's from_pretrained passes its other keywords on to __init__: the weights follow
        return super().from_pretrained(pretrained_name_or_path, config=config, weights_follow=True, **kwargs)

    def __init__(self, config: ForgeConfig, *, weights_follow: bool = False, **kwargs):
        """`weights_follow`: a checkpoint's weights are loaded after construction (from_pretrained), so
        nothing is read from the dataset or from keypoint_model_path. `dataset_meta` (lerobot-train's):
        the training set, for sigma, the history table and the model card."""
        super().__init__(config)
        config.validate_features()
        self.config = config
        h, w = config.image_size
        self.register_buffer("px_scale", torch.tensor([w / 2.0, h / 2.0]), persistent=False)
        fresh = config.pretrained_path is None and not weights_follow
        meta = kwargs.get("dataset_meta")
        self.keypoint_flow = KeypointFlow(config) if config.has_system2 else None
        self.action_flow = ActionFlow(config) if config.stage == "actions" else None
        own_scale = config.stage == "keypoints" or config.variant == "gt_keypoints"  # else System 2's
        if fresh and own_scale and config.needs_motion_scale and config.keypoint_motion_scale is None:
            if meta is None or getattr(meta, "root", None) is None:
                raise ValueError("policy.keypoint_coords=displacement (or keypoint_history=relative) needs "
                                 "policy.keypoint_motion_scale: lerobot-train computes it from the dataset; without "
                                 "one, pass it (motion_scale_from_dataset(root)) or set --policy.keypoint_coords=absolute")
            config.keypoint_motion_scale = motion_scale_from_dataset(meta.root, config.track_indices, config.image_size,
                                                                     config.num_keypoints)
        if config.variant == "fm_affordance" and config.stage == "actions":
            self.register_buffer("affordance_images", affordance_images(config))  # persistent: in model.safetensors
        if config.stage == "actions" and self.keypoint_flow is not None:
            # fresh stage-2 training only: a saved policy (from_pretrained, lerobot-eval, --resume) carries
            # System 2 in its own model.safetensors and never reads keypoint_model_path
            if fresh:
                load_keypoint_model(config, self.keypoint_flow, Path(config.keypoint_model_path))
            self.keypoint_flow.requires_grad_(False)
            self.keypoint_flow.eval()
        self._dataset_meta = meta  # lerobot-train's dataset: named in the model card
        self._history_table = self._make_history_table(meta)
        self.last_keypoint_plan: Tensor | None = None  # (B, H, K, 2) pixels, from the last System 2 call
        self._plan_cache = PlanCache(config.plan_cache_reuse)  # stage-2 training with plan_cache_reuse > 0
        self._cond_cache = System2ConditionCache()  # stage-2 training: System 2's condition of each frame
        self.reset()

    def _make_history_table(self, meta) -> HistoryTable | None:
        """The training dataset's state and keypoint columns, for history windows by index (history.py)."""
        c = self.config
        if c.n_obs_steps == 1 or not c.history_from_index or meta is None or getattr(meta, "root", None) is None:
            return None
        keys = [k for k in (OBS_KEYPOINTS, OBS_STATE) if k in c.input_features]
        state_mode = c.normalization_mapping.get("STATE")
        if OBS_STATE in keys and state_mode not in (NormalizationMode.MEAN_STD, NormalizationMode.IDENTITY):
            raise ValueError(f"--policy.history_from_index=true normalises the state history as MEAN_STD or IDENTITY, "
                             f"the policy has STATE={state_mode}: set --policy.history_from_index=false")
        normalize = (OBS_STATE,) if OBS_STATE in keys and state_mode == NormalizationMode.MEAN_STD else ()
        return HistoryTable(meta.root, keys, c.n_obs_steps, getattr(meta, "stats", None), normalize)

    def _affordance(self, batch: dict) -> Tensor:
        return affordance_of(batch, self.config.affordance_tasks, self.affordance_images)

    def train(self, mode: bool = True):
        super().train(mode)
        if self.config.stage == "actions" and self.keypoint_flow is not None:
            self.keypoint_flow.eval()  # frozen System 2 (Sec. 3.3)
        return self

    def get_optim_params(self) -> list:
        return [p for p in self.parameters() if p.requires_grad]

    # ------------------------------------------------------------------ model card
    def _save_pretrained(self, save_directory: Path, state_dict: dict[str, Tensor] | None = None) -> None:
        """LeRobot's save, plus README.md: FORGE's model card (what it is, which stage, data, how to run it)."""
        super()._save_pretrained(save_directory, state_dict)
        card = self.generate_model_card(None, self.config.type, self.config.license, self.config.tags,
                                        dataset_meta=self._dataset_meta, policy_path=str(save_directory))
        card.save(str(Path(save_directory) / "README.md"))
    def generate_model_card(self, dataset_repo_id, model_type, license, tags, cfg=None, dataset_meta=None,
                            policy_path: str | None = None):
        """FORGE's card (model_card.py), used by save_pretrained and by LeRobot's push_model_to_hub."""
        return forge_model_card(self.config, dataset_repo_id, license, tags, cfg,
                                dataset_meta if dataset_meta is not None else self._dataset_meta, policy_path)

    def reset(self):
        self._queues = {OBS_STATE: deque(maxlen=self.config.n_obs_steps), OBS_KEYPOINTS: deque(maxlen=self.config.n_obs_steps)}
        self._action_queue: deque[Tensor] = deque(maxlen=self.config.n_action_steps)

    # ------------------------------------------------------------------ inputs
    def _unflatten(self, batch: dict) -> dict:
        """Datasets store keypoints flat, (..., 2K) and (..., H * K * 2) (LeRobot's convention for named
        state vectors); the networks take (..., K, 2) and (..., H, K, 2). Either layout is accepted."""
        c, out = self.config, dict(batch)
        k = c.num_keypoints
        kp = out.get(OBS_KEYPOINTS)
        if kp is not None and not (kp.dim() >= 2 and tuple(kp.shape[-2:]) == (k, 2)):
            out[OBS_KEYPOINTS] = kp.reshape(*kp.shape[:-1], k, 2)
        fut = out.get(OBS_KEYPOINTS_FUTURE)
        if fut is not None and not (fut.dim() >= 3 and tuple(fut.shape[-3:]) == (c.horizon, k, 2)):
            out[OBS_KEYPOINTS_FUTURE] = fut.reshape(*fut.shape[:-1], c.horizon, k, 2)
        return out

    def _initial_points(self, batch: dict) -> Tensor:
        """(B, 2, 2) normalised: the first frame's hitting and target points (variant fm)."""
        if OBS_ENV_STATE not in batch:
            raise KeyError(f"--policy.variant={self.config.variant} conditions on {OBS_ENV_STATE}, which this batch lacks: "
                           "the dataset or env must provide it (forge-build-sim and --env.type=toolhit do)")
        env = batch[OBS_ENV_STATE]
        if env.dim() == 3:  # a training window: constant in an episode, take the current step
            env = env[:, -1]
        return self._norm_kp(env.reshape(env.shape[0], 2, 2))

    def _norm_kp(self, px: Tensor) -> Tensor:
        return px / self.px_scale - 1.0

    def _denorm_kp(self, x: Tensor) -> Tensor:
        return (x + 1.0) * self.px_scale

    def _inference_image(self, batch: dict) -> Tensor:
        """The current camera image, refused unless it has the size the policy was trained on: its keypoints
        are pixels of that image, so another size would scale every point it is told or plans by the ratio."""
        key = self.config.image_key
        if key not in batch:
            raise KeyError(f"the observation has no {key}, the camera this policy was trained on "
                           f"(it has {sorted(k for k in batch if k.startswith('observation.images'))})")
        image = self._current(batch, key)
        h, w = image.shape[-2:]
        want = tuple(self.config.image_size)
        if (h, w) != want:
            raise ValueError(f"{key} is {h}x{w} px but this policy was trained on {want[0]}x{want[1]} px, and its "
                             f"keypoints are pixels of that image: evaluate at that size (lerobot-eval "
                             f"--env.observation_height={want[0]} --env.observation_width={want[1]})")
        return image

    def _current(self, batch: dict, key: str) -> Tensor:
        """The last history step of a windowed tensor, or the tensor itself at inference."""
        x = batch[key]
        windowed = {OBS_KEYPOINTS: 4, OBS_STATE: 3, OBS_KEYPOINTS_FUTURE: 5}.get(key, 5)
        return x[:, -1] if x.dim() == windowed else x

    def _history(self, batch: dict, key: str, ndim_single: int, training: bool = False) -> Tensor:
        """(B, n_obs, ...): a window as given (select_action builds one from its queues), the training window
        (a single step when n_obs_steps is 1: LeRobot loads no window then; else read by index from the
        dataset, history.py), or for a single observation outside select_action that observation repeated
        (an episode's first step). Never touches the queues."""
        x = batch[key]
        if x.dim() == ndim_single + 1:
            return x
        if training and self.config.n_obs_steps > 1:
            if self._history_table is None or "index" not in batch:
                raise ValueError(f"--policy.n_obs_steps={self.config.n_obs_steps} with history_from_index needs the "
                                 "training dataset (lerobot-train passes it) and each sample's 'index'; elsewhere pass "
                                 "dataset_meta=, give windowed inputs, or set --policy.history_from_index=false")
            win = self._history_table.window(key, batch["index"]).to(x.device, x.dtype)
            win = win.reshape(x.shape[0], self.config.n_obs_steps, *x.shape[1:])
            if not torch.allclose(win[:, -1], x, atol=1e-3, rtol=1e-4):
                raise ValueError(f"the {key} history read from the dataset disagrees with the batch's own current "
                                 "frame (another dataset or normalisation?): set --policy.history_from_index=false")
            return win
        return x.unsqueeze(1).expand(x.shape[0], 1 if training else self.config.n_obs_steps, *x.shape[1:])

    def _perturb(self, plan_px: Tensor) -> Tensor:
        """Shift each predicted keypoint by 1-5 px (random direction) with probability 0.5 (Sec. 3.3): per
        point and step ("independent"), or per point, growing linearly over the H steps ("drift")."""
        c = self.config
        drift = c.perturb_mode == "drift"
        shape = (plan_px.shape[0], *plan_px.shape[2:-1]) if drift else plan_px.shape[:-1]  # (B, K) or (B, H, K)
        shift = torch.empty(shape, device=plan_px.device).uniform_(c.perturb_min_px, c.perturb_max_px)
        angle = torch.rand(shape, device=plan_px.device) * 2 * torch.pi
        offset = torch.stack([angle.cos(), angle.sin()], dim=-1) * shift[..., None]
        on = (torch.rand(shape, device=plan_px.device) < c.perturb_prob)[..., None]
        if drift:  # step h of H gets h / H of the point's offset
            ramp = torch.arange(1, plan_px.shape[1] + 1, device=plan_px.device, dtype=plan_px.dtype) / plan_px.shape[1]
            return plan_px + (offset * on)[:, None] * ramp.view(1, -1, 1, 1)
        return plan_px + offset * on

    def _plan(self, batch: dict, image: Tensor, kp_hist: Tensor | None, training: bool,
              shift: Tensor | None = None) -> Tensor:
        """System 1's keypoint condition, normalised and flat (B, plan_dim): see ActionFlow. `shift` (B, 2),
        normalised units: System 1's shift augmentation, added to every point it is told (the plan is
        sampled from the unshifted inputs, so System 2 sees what it was trained on)."""
        c = self.config
        move = (lambda x: x + shift.view(shift.shape[0], *([1] * (x.dim() - 2)), 2)) if shift is not None else (lambda x: x)
        if c.variant in ("fm", "fm_affordance"):
            parts = [move(self._initial_points(batch)).flatten(1)]
            if c.fm_current_keypoints:
                if kp_hist is None:
                    raise KeyError(f"--policy.fm_current_keypoints=true conditions on {OBS_KEYPOINTS}, which this batch lacks")
                parts.append(move(kp_hist[:, -1]).flatten(1))
            return torch.cat(parts, dim=-1)
        idx = c.track_indices
        if c.variant == "gt_keypoints":
            if OBS_KEYPOINTS_FUTURE not in batch:
                raise KeyError(f"--policy.variant=gt_keypoints needs {OBS_KEYPOINTS_FUTURE} in every batch (an oracle: "
                               "a dataset, or lerobot-eval --env.oracle_keypoints=true)")
            plan_px = self._current(batch, OBS_KEYPOINTS_FUTURE)[:, :, idx]
            if training and c.config_version >= 2:  # the oracle's plan is perturbed as FORGE's (version 1: not)
                plan_px = self._perturb(plan_px)
        else:
            plan_px = self._sample_plan(batch, image, kp_hist[:, :, idx], training)
            self.last_keypoint_plan = plan_px.detach()
            if training:
                plan_px = self._perturb(plan_px)
        plan = move(self._norm_kp(plan_px))  # (B, H, len(idx), 2): System 2 predicts only idx
        current = move(kp_hist[:, -1, idx])  # x_t: the observed keypoints of the current step, normalised
        parts = [plan.flatten(1)]
        if c.condition_current_keypoints:
            if c.displacement:  # the plan as its motion from x_t, in System 2's own units
                parts = [((plan - current[:, None]) / c.keypoint_motion_scale).flatten(1)]
            parts.insert(0, current.flatten(1))
        if c.uses_env_state:
            parts.append(move(self._initial_points(batch)).flatten(1))
        return torch.cat(parts, dim=-1)

    @torch.no_grad()
    def _sample_plan(self, batch: dict, image: Tensor, kp_hist: Tensor, training: bool) -> Tensor:
        """(B, H, K, 2) pixels: one System 2 sample per row. In stage-2 training System 2's condition of
        a frame is computed once (System2ConditionCache) and a fresh plan sampled from it every visit."""
        c = self.config
        if training and "index" in batch:
            if c.plan_cache_reuse > 0:
                return self._plan_cache.get(batch["index"], image, kp_hist,
                                            lambda i, k: self._denorm_kp(self.keypoint_flow.sample(i, k)),
                                            self.keypoint_flow.sample_shape)
            if c.cache_system2_condition:
                cond = self._cond_cache.get(batch["index"], image, kp_hist, self.keypoint_flow.condition)
                return self._denorm_kp(self.keypoint_flow.sample_from(cond, kp_hist[:, -1]))
        return self._denorm_kp(self.keypoint_flow.sample(image, kp_hist))

    # ------------------------------------------------------------------ training
    def _kp_hist(self, batch: dict, training: bool = False) -> Tensor | None:
        if OBS_KEYPOINTS not in batch:
            return None  # variant fm on a dataset without keypoints
        return self._norm_kp(self._history(batch, OBS_KEYPOINTS, 3, training))

    def forward(self, batch: dict[str, Tensor], reduction: str = "mean") -> tuple[Tensor, dict]:
        """The stage's flow-matching loss: a scalar, or (B,) per sample with reduction="none" (what
        lerobot-train asks for when it weights samples)."""
        c = self.config
        batch = self._unflatten(batch)
        image = self._current(batch, c.image_key)
        kp_hist = self._kp_hist(batch, training=True)
        if c.stage == "keypoints":
            idx = c.track_indices
            future = self._norm_kp(self._current(batch, OBS_KEYPOINTS_FUTURE)[:, :, idx])
            mask = None
            if KEYPOINTS_FUTURE_IS_PAD in batch:
                mask = (~batch[KEYPOINTS_FUTURE_IS_PAD].bool()).view(future.shape[0], c.horizon, 1, 1)
            kp_in = kp_hist[:, :, idx]
            if c.keypoint_shift_augment:
                image, (kp_in, future) = shift_augment(image, [kp_in, future], c.keypoint_shift_augment,
                                                       self.px_scale)
            loss = self.keypoint_flow.loss(image, kp_in, future, mask, reduction)
            return loss, {"loss_keypoints": loss.mean().item()}
        shift = None
        if c.action_shift_augment:  # one offset per sample for the image and every point System 1 is told
            d = torch.randint(-c.action_shift_augment, c.action_shift_augment + 1, (image.shape[0], 2), device=image.device)
            shift = d.to(self.px_scale.dtype) / self.px_scale
        plan = self._plan(batch, image, kp_hist, training=True, shift=shift)
        if shift is not None:
            image = shift_image(image, d, c.action_shift_augment)
        state = self._history(batch, OBS_STATE, 2, training=True) if c.state_dim else None
        cond = self.action_flow.condition(image, state, plan, self._affordance(batch) if c.variant == "fm_affordance" else None)
        mask = None
        if "action_is_pad" in batch:
            mask = (~batch["action_is_pad"].bool())[..., None]
        loss = self.action_flow.loss(cond, batch[ACTION], mask, reduction)
        return loss, {"loss_actions": loss.mean().item()}

    # ------------------------------------------------------------------ inference
    @torch.no_grad()
    def predict_keypoints(self, batch: dict[str, Tensor]) -> Tensor:
        """System 2's keypoint plan (B, H, K, 2) pixels for the current observation."""
        if self.keypoint_flow is None:
            raise RuntimeError(f"--policy.variant={self.config.variant} has no System 2")
        batch = self._unflatten(batch)
        image = self._inference_image(batch)
        kp_hist = self._kp_hist(batch)
        self.last_keypoint_plan = self._denorm_kp(self.keypoint_flow.sample(image, kp_hist[:, :, self.config.track_indices]))
        return self.last_keypoint_plan

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        c = self.config
        if self.action_flow is None:
            raise RuntimeError("this is a stage-1 (keypoints) forge model: it predicts keypoint plans "
                               "(predict_keypoints), not actions; train stage 2 with --policy.stage=actions")
        batch = self._unflatten(batch)
        image = self._inference_image(batch)
        kp_hist = self._kp_hist(batch)
        plan = self._plan(batch, image, kp_hist, training=False)
        state = self._history(batch, OBS_STATE, 2) if c.state_dim else None
        aff = self._affordance(batch) if c.variant == "fm_affordance" else None
        return self.action_flow.sample(self.action_flow.condition(image, state, plan, aff))

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """One action; a new chunk every n_action_steps. The observation queues (the history System 2 and
        System 1 read) are filled here on every call, as LeRobot's policies do, padded at an episode's start
        with its first observation; predict_action_chunk then gets the windows."""
        batch = self._unflatten(batch)
        windows = {}
        for key in (OBS_KEYPOINTS, OBS_STATE):
            if key in batch and (key != OBS_STATE or self.config.state_dim):
                q = self._queues[key]
                q.extend([batch[key]] * (q.maxlen - len(q)) if not q else [batch[key]])
                windows[key] = torch.stack(list(q), dim=1)
        if len(self._action_queue) == 0:
            chunk = self.predict_action_chunk({**batch, **windows})[:, : self.config.n_action_steps]
            self._action_queue.extend(chunk.transpose(0, 1))
        return self._action_queue.popleft()
