"""The `forge` policy: System 2 (KeypointFlow) predicts the keypoint plan, System 1 (ActionFlow) grounds it.

FORGE, Sec. 3.3 (Eq. 1-5) and Appx. A.3. Shapes: keypoints (B, K, 2) pixels, x right, y down; a keypoint
trajectory (B, H, K, 2); an action chunk (B, chunk, action_dim). Inside the networks keypoints are
scaled by the image size to [-1, 1] (a fixed map, so stage 1 and stage 2 agree whatever their
datasets' statistics); state and actions are standardised by LeRobot's processors.
"""

from __future__ import annotations

import json
from collections import deque
from pathlib import Path

import torch
from lerobot.configs.types import NormalizationMode
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import ACTION, OBS_STATE
from torch import Tensor, nn

from .configuration_forge import (LEGACY_V1, KEYPOINTS_FUTURE_IS_PAD, OBS_ENV_STATE, OBS_KEYPOINTS,
                                  OBS_KEYPOINTS_FUTURE, ForgeConfig)
from .flow_matching import VelocityMLP, flow_matching_loss, integrate
from .history import HistoryTable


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
        self.kp_encoder = mlp(cfg.n_obs_steps * k * 2, cfg.keypoint_feature_dim, cfg.hidden_dim)  # E_kp
        self.velocity = VelocityMLP((h, k, 2), cfg.image_feature_dim + cfg.keypoint_feature_dim, cfg.hidden_dim,
                                    cfg.num_blocks, cfg.time_embed_dim)

    def kp_input(self, kp_hist: Tensor) -> Tensor:
        """What E_kp reads (B, n_obs * K * 2) of kp_hist (B, n_obs, K, 2) normalised: with
        keypoint_history="relative" the earlier steps as offsets from x_t in motion units, then x_t."""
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
        x = integrate(lambda x, t: self.velocity(x, t, cond), shape, self.cfg.num_inference_steps,
                      self.cfg.integrator, cond.device, generator)
        return self.from_flow(x, current)

    def sample(self, image: Tensor, kp_hist: Tensor, generator: torch.Generator | None = None) -> Tensor:
        """A plan (B, H, K, 2), normalised: one sample of Eq. 2 for the current image and history."""
        return self.sample_from(self.condition(image, kp_hist), kp_hist[:, -1], generator)


def motion_scale_from_dataset(root: str | Path, indices: list[int] | None = None, image_size: tuple[int, int] | None = None,
                              num_keypoints: int = 7) -> float:
    """sigma of the displacement coordinates: the RMS of X_{t+h} - x_t over a dataset's frames (the
    unpadded future steps of `indices`' points), in normalised units (pixels / (image side / 2)). Read
    from the dataset's parquet files (no video is decoded)."""
    import numpy as np
    import pyarrow.parquet as pq

    root = Path(root)
    files = sorted((root / "data").glob("**/*.parquet"))
    if not files:
        raise FileNotFoundError(f"{root} has no data/**/*.parquet: is it a LeRobotDataset root?")
    if image_size is None:
        info = json.loads((root / "meta" / "info.json").read_text())
        shape = next(f["shape"] for k, f in info["features"].items() if k.startswith("observation.images."))
        image_size = (int(shape[0]), int(shape[1]))  # (height, width, channels) in info.json
    half = np.array([image_size[1] / 2.0, image_size[0] / 2.0])
    sq, count = 0.0, 0
    for f in files:
        cols = ["observation.keypoints", "observation.keypoints_future", "keypoints_future_is_pad"]
        table = pq.read_table(f, columns=cols)
        kp = np.stack(table.column(cols[0]).to_numpy(zero_copy_only=False)).reshape(-1, 1, num_keypoints, 2)
        fut = np.stack(table.column(cols[1]).to_numpy(zero_copy_only=False)).reshape(len(kp), -1, num_keypoints, 2)
        pad = np.stack(table.column(cols[2]).to_numpy(zero_copy_only=False)).astype(bool)
        d = (fut - kp) / half
        if indices is not None:
            d = d[:, :, indices]
        d = d[~pad]
        sq += float((d ** 2).sum())
        count += d.size
    if count == 0:
        raise ValueError(f"{root} has no unpadded future keypoints to compute the motion scale from")
    return max(float(np.sqrt(sq / count)), 1e-4)


def plan_dim(cfg: ForgeConfig) -> int:
    """Length of System 1's flat keypoint condition (see ActionFlow)."""
    if cfg.variant in ("fm", "fm_affordance"):
        return 2 * 2
    steps = cfg.horizon + (1 if cfg.condition_current_keypoints else 0)
    return steps * len(cfg.track_indices) * 2 + (2 * 2 if cfg.uses_env_state else 0)


class ActionFlow(nn.Module):
    """System 1, the grounded execution policy pi_sys1(A_{t:t+H} | o_t, q_t, X~_{t:t+H}) (Eq. 5).

    The keypoint condition (`plan`, flat) by variant: forge and gt_keypoints [x_t, plan] (the current
    keypoints, then the (B, H, K, 2) plan as its motion from x_t in displacement coordinates) and the
    initial hitting and target points (`observation.environment_state`), or with
    condition_current_keypoints / condition_initial_points off the plan alone; atm the tool points'
    tracks likewise, always with the initial points; fm and fm_affordance those initial points only:
    every method gets the image, state and the initial hitting and target points (Sec. 4.1). fm_affordance adds E_aff(I_aff), a
    time-invariant image feature (Appx. A)."""

    def __init__(self, cfg: ForgeConfig):
        super().__init__()
        self.cfg = cfg
        self.image = ImageEncoder(cfg)
        self.state = mlp(cfg.n_obs_steps * cfg.state_dim, cfg.hidden_dim // 2, cfg.hidden_dim) if cfg.state_dim else None
        self.plan = mlp(plan_dim(cfg), cfg.keypoint_feature_dim, cfg.hidden_dim)
        self.affordance = ImageEncoder(cfg) if cfg.variant == "fm_affordance" else None  # E_aff
        cond = cfg.image_feature_dim + cfg.keypoint_feature_dim + (cfg.hidden_dim // 2 if cfg.state_dim else 0)
        cond += cfg.image_feature_dim if self.affordance is not None else 0
        self.velocity = VelocityMLP((cfg.chunk_size, cfg.action_dim), cond, cfg.hidden_dim, cfg.num_blocks,
                                    cfg.time_embed_dim)

    def condition(self, image: Tensor, state_hist: Tensor | None, plan: Tensor,
                  affordance: Tensor | None = None) -> Tensor:
        parts = [self.image(image), self.plan(plan.flatten(1))]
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


def read_affordance_dir(path: Path, size: int) -> tuple[Tensor, list[str]]:
    """index.json ({task string: image file}) and its images -> ((N, 3, size, size) in [0, 1], tasks)."""
    import numpy as np
    from PIL import Image

    index_file = path / "index.json"
    if not index_file.exists():
        raise FileNotFoundError(f"--policy.affordance_dir={path} has no index.json: render ToolHit's affordance images "
                                f"with: python -m forge_datasets.affordance --out {path}")
    index = json.loads(index_file.read_text())
    if not isinstance(index, dict) or not index:
        raise ValueError(f"{index_file} must map task strings to image files, got {type(index).__name__}")
    images = []
    for task, name in index.items():
        f = path / name
        if not f.exists():
            raise FileNotFoundError(f"{index_file} names {name} for task {task!r}, which is not in {path}")
        img = Image.open(f).convert("RGB").resize((size, size), Image.BILINEAR)
        images.append(torch.from_numpy(np.asarray(img).copy()).permute(2, 0, 1).float() / 255.0)
    return torch.stack(images), list(index)


def saved_config_json(path, hub: dict | None = None) -> dict:
    """The raw config.json of a saved policy (a folder, or a Hub repo through the cache)."""
    local = Path(path) / "config.json"
    if local.exists():
        return json.loads(local.read_text())
    from huggingface_hub import hf_hub_download

    hub = {k: v for k, v in (hub or {}).items() if k != "resume_download"}
    return json.loads(Path(hf_hub_download(repo_id=str(path), filename="config.json", **hub)).read_text())


def upgrade_legacy_config(config: ForgeConfig, raw: dict) -> None:
    """A version-1 config.json (no config_version) lacks the fields version 2 added, which draccus then
    fills with version 2's defaults; restore what version 1 meant by them."""
    if "keypoint_history" not in raw:  # saved before the relative history: E_kp read absolute points
        config.keypoint_history = "absolute"
    if "config_version" in raw:
        return
    for name, value in LEGACY_V1.items():
        setattr(config, name, value)
    config.keypoint_motion_scale = None
    config.config_version = 1


class System2ConditionCache:
    """Stage 2: the frozen System 2's condition (image and keypoint encoders, eval mode) of each frame,
    by dataset index, computed the first time the frame is seen. Each row remembers a checksum of its
    image; a frame whose image differs on a later visit (image augmentation) is recomputed, so the
    cache never changes what System 2 is conditioned on."""

    def __init__(self):
        self.cond: Tensor | None = None  # (N, cond_dim)
        self.check: Tensor | None = None  # (N,) image checksum; NaN = not computed

    @staticmethod
    def _checksum(image: Tensor) -> Tensor:
        """A weighted sum of every 31st value of each image: any augmentation (crop, colour, noise) moves it."""
        x = image.flatten(1)[:, ::31].double()
        w = torch.linspace(1.0, 2.0, x.shape[1], device=image.device, dtype=torch.float64)
        return x @ w

    @torch.no_grad()
    def get(self, index: Tensor, image: Tensor, kp_hist: Tensor, condition) -> Tensor:
        index = index.reshape(-1).long().to(image.device)
        n = int(index.max()) + 1
        check = self._checksum(image)
        if self.cond is None or len(self.cond) < n:
            grow = max(n, 2 * len(self.cond) if self.cond is not None else n)
            new_check = torch.full((grow,), float("nan"), dtype=torch.float64, device=image.device)
            new_cond = None
            if self.cond is not None:
                new_check[: len(self.check)] = self.check
                new_cond = torch.zeros(grow, self.cond.shape[1], device=image.device)
                new_cond[: len(self.cond)] = self.cond
            self.cond, self.check = new_cond, new_check
        stale = ~torch.isclose(self.check[index], check, rtol=1e-9, atol=1e-6)  # NaN: never computed
        if stale.any():
            fresh = condition(image[stale], kp_hist[stale])
            if self.cond is None:
                self.cond = torch.zeros(len(self.check), fresh.shape[1], device=image.device)
            self.cond[index[stale]] = fresh
            self.check[index[stale]] = check[stale]
        return self.cond[index]


class ForgePolicy(PreTrainedPolicy):
    """FORGE (Functional Reasoning and Grounded Execution) as a LeRobot policy."""

    config_class = ForgeConfig
    name = "forge"
    _from_checkpoint = False  # True while from_pretrained builds the policy (its weights follow)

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
        ForgePolicy._from_checkpoint = True
        try:
            return super().from_pretrained(pretrained_name_or_path, config=config, **kwargs)
        finally:
            ForgePolicy._from_checkpoint = False

    def __init__(self, config: ForgeConfig, **kwargs):
        super().__init__(config)
        config.validate_features()
        self.config = config
        h, w = config.image_size
        self.register_buffer("px_scale", torch.tensor([w / 2.0, h / 2.0]), persistent=False)
        fresh = config.pretrained_path is None and not ForgePolicy._from_checkpoint
        self.keypoint_flow = KeypointFlow(config) if config.has_system2 else None
        self.action_flow = ActionFlow(config) if config.stage == "actions" else None
        own_scale = config.stage == "keypoints" or config.variant == "gt_keypoints"  # else System 2's
        if fresh and own_scale and config.needs_motion_scale and config.keypoint_motion_scale is None:
            meta = kwargs.get("dataset_meta")
            if meta is None or getattr(meta, "root", None) is None:
                raise ValueError("policy.keypoint_coords=displacement (or keypoint_history=relative) needs policy.keypoint_motion_scale: lerobot-train "
                                 "computes it from the dataset; without one, pass it (motion_scale_from_dataset(root)) "
                                 "or set --policy.keypoint_coords=absolute")
            config.keypoint_motion_scale = motion_scale_from_dataset(meta.root, config.track_indices, config.image_size,
                                                                     config.num_keypoints)
        if config.variant == "fm_affordance" and config.stage == "actions":
            self._init_affordance()
        if config.stage == "actions" and self.keypoint_flow is not None:
            # fresh stage-2 training only: a saved policy (from_pretrained, lerobot-eval, --resume) carries
            # System 2 in its own model.safetensors and never reads keypoint_model_path
            if fresh:
                self._load_keypoint_model(Path(config.keypoint_model_path))
            self.keypoint_flow.requires_grad_(False)
            self.keypoint_flow.eval()
        self._dataset_meta = kwargs.get("dataset_meta")  # lerobot-train's dataset: named in the model card
        self._history_table = self._make_history_table(kwargs.get("dataset_meta"))
        self.last_keypoint_plan: Tensor | None = None  # (B, H, K, 2) pixels, from the last System 2 call
        self._plan_cache: Tensor | None = None  # (N, H, K, 2) pixels by dataset index (plan_cache_reuse > 0)
        self._plan_uses: Tensor | None = None  # (N,) reuses left per cached plan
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

    # ------------------------------------------------------------------ stage-1 weights
    def _load_keypoint_model(self, path: Path) -> None:
        from safetensors.torch import load_file

        cfg_file, weights = path / "config.json", path / "model.safetensors"
        if not weights.exists() or not cfg_file.exists():
            raise FileNotFoundError(
                f"--policy.keypoint_model_path={path} has no config.json/model.safetensors: point it at the stage-1 "
                "run's checkpoints/last/pretrained_model"
            )
        stage1 = json.loads(cfg_file.read_text())
        stage1 = {**LEGACY_V1, "keypoint_motion_scale": None, **stage1} if "config_version" not in stage1 else stage1
        if stage1.get("variant", "forge") != self.config.variant:
            raise ValueError(f"--policy.keypoint_model_path={path} is a stage-1 --policy.variant={stage1.get('variant')} "
                             f"model, this run is --policy.variant={self.config.variant}: train its own stage 1")
        for name in ("num_keypoints", "horizon", "n_obs_steps", "vision_backbone", "image_feature_dim",
                     "keypoint_feature_dim", "hidden_dim", "num_blocks", "time_embed_dim"):
            if stage1.get(name) != getattr(self.config, name):
                raise ValueError(f"the stage-1 model has {name}={stage1.get(name)} but this run has "
                                 f"{getattr(self.config, name)}: set --policy.{name}={stage1.get(name)}")
        # System 2 is used in its own coordinates: stage 2 takes them (and their scale) from its checkpoint
        self.config.keypoint_coords = stage1["keypoint_coords"]
        self.config.keypoint_history = stage1.get("keypoint_history", "absolute")
        self.config.keypoint_motion_scale = stage1.get("keypoint_motion_scale")
        if self.config.needs_motion_scale and self.config.keypoint_motion_scale is None:
            raise ValueError(f"{cfg_file} says keypoint_coords=displacement but has no keypoint_motion_scale: retrain "
                             "stage 1 with this lerobot_policy_forge")
        state = load_file(str(weights))
        sub = {k.removeprefix("keypoint_flow."): v for k, v in state.items() if k.startswith("keypoint_flow.")}
        if not sub:
            raise ValueError(f"{weights} holds no System 2 (keypoint_flow) weights: is it a stage-1 forge checkpoint?")
        self.keypoint_flow.load_state_dict(sub, strict=True)

    # ------------------------------------------------------------------ affordance images (fm_affordance)
    def _init_affordance(self) -> None:
        """A (N, 3, S, S) buffer of the affordance images, row i for task `affordance_tasks[i]`: read from
        `affordance_dir` for a fresh training, else zeros that the checkpoint's weights overwrite (so a
        saved policy needs nothing but its own folder)."""
        c, s = self.config, self.config.affordance_size
        if not c.affordance_tasks:  # a fresh training (a saved policy lists its tasks in config.json)
            images, tasks = read_affordance_dir(Path(c.affordance_dir), s)
            c.affordance_tasks = tasks
        else:
            images = torch.zeros(len(c.affordance_tasks), 3, s, s)
        self.register_buffer("affordance_images", images)  # persistent: saved in model.safetensors

    def _affordance(self, batch: dict) -> Tensor:
        """(B, 3, S, S): each sample's affordance image, found by its task string."""
        tasks = batch.get("task")
        if tasks is None:
            raise KeyError("--policy.variant=fm_affordance finds each sample's affordance image by its task string, "
                           "but the batch has no 'task': use a LeRobotDataset / env that provides it")
        if isinstance(tasks, str):
            tasks = [tasks]
        known = {t: i for i, t in enumerate(self.config.affordance_tasks)}
        missing = sorted({t for t in tasks if t not in known})
        if missing:
            raise KeyError(f"no affordance image for task {missing[0]!r}; the policy has images for "
                           f"{self.config.affordance_tasks}: add it to --policy.affordance_dir's index.json")
        idx = torch.tensor([known[t] for t in tasks], device=self.affordance_images.device)
        return self.affordance_images[idx]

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
        """FORGE's card (lerobot_forge/templates), used by save_pretrained and by LeRobot's push_model_to_hub;
        filled with LeRobot's own card context (training budget, dataset) where it is known."""
        from huggingface_hub import ModelCard, ModelCardData
        from lerobot.policies.pretrained import _build_card_context

        from .citation import BIBTEX, PAPER_URL

        meta = dataset_meta if dataset_meta is not None else self._dataset_meta
        repo = dataset_repo_id or (meta.repo_id if meta is not None else None)
        context = _build_card_context(cfg, meta, self.config.input_features, self.config.output_features)
        if context["dataset"] is not None and meta is not None and getattr(meta, "root", None) is not None:
            context["dataset"]["root"] = str(meta.root)
        tools = []
        if meta is not None:
            try:
                from gym_toolhit.tools import TOOLS, task_description

                tasks = {str(t) for t in meta.tasks.index}
                tools = [t for t in TOOLS if task_description(t) in tasks]
            except ImportError:  # a machine without MuJoCo: the task strings are in the dataset section
                pass
        unseen = [t for t in ("scoop", "shoe", "book") if t not in tools]
        split = None
        if tools and self.config.stage == "actions":
            split = f"seen tools; evaluate on the unseen {', '.join(unseen)}" if unseen else "all tools"
        elif tools:
            split = "action-free keypoints of every tool" if len(tools) == 7 else "action-free keypoints"
        variants = {"fm": "System 1 alone, told the initial hitting and target points (the paper's FM baseline)",
                    "gt_keypoints": "System 1 on pre-extracted keypoint trajectories (Tab. 2's oracle)",
                    "atm": "an ATM-style track predictor on the 5 tool points, no hitting or target point",
                    "fm_affordance": "System 1 with a per-tool affordance image (Tab. 2)"}
        stage = self.config.stage
        card_data = ModelCardData(license=license or "apache-2.0", library_name="lerobot", pipeline_tag="robotics",
                                  tags=sorted(set(tags or []) | {"robotics", "lerobot", "forge", "tool-use"}),
                                  model_name="forge", datasets=repo)
        template = (Path(__file__).parent / "templates" / "forge_modelcard_template.md").read_text()
        return ModelCard.from_template(
            card_data, template_str=template, **context, stage=stage, variant=self.config.variant,
            stage_name="stage 1: System 2, keypoint trajectories" if stage == "keypoints" else
            "stage 2: System 1, actions", variant_text=variants.get(self.config.variant, ""),
            has_system2=self.config.has_system2, condition_current_keypoints=self.config.condition_current_keypoints,
            uses_env_state=self.config.uses_env_state, keypoint_coords=self.config.keypoint_coords,
            keypoint_motion_scale=(f"{self.config.keypoint_motion_scale:.4f}" if self.config.keypoint_motion_scale
                                   else None),
            image_size=list(self.config.image_size), n_obs_steps=self.config.n_obs_steps, horizon=self.config.horizon,
            n_action_steps=self.config.n_action_steps, license=license or "apache-2.0", tools=tools, split=split,
            policy_repo_id=getattr(self.config, "repo_id", None),
            policy_path=getattr(self.config, "repo_id", None) or policy_path or "<pretrained_model folder>",
            citation=BIBTEX, paper_url=PAPER_URL)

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

    def _current(self, batch: dict, key: str) -> Tensor:
        """The last history step of a windowed tensor, or the tensor itself at inference."""
        x = batch[key]
        windowed = {OBS_KEYPOINTS: 4, OBS_STATE: 3, OBS_KEYPOINTS_FUTURE: 5}.get(key, 5)
        return x[:, -1] if x.dim() == windowed else x

    def _history(self, batch: dict, key: str, ndim_single: int, training: bool = False) -> Tensor:
        """(B, n_obs, ...): the training window as given (a single step when n_obs_steps is 1: LeRobot loads
        no window then), or at inference the rolling queue of observations."""
        x = batch[key]
        if x.dim() == ndim_single + 1:
            return x
        if training:
            if self.config.n_obs_steps == 1:
                return x.unsqueeze(1)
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
        q = self._queues[key]
        if not q:
            q.extend([x] * self.config.n_obs_steps)  # pad the start of an episode with the first observation
        else:
            q.append(x)
        return torch.stack(list(q), dim=1)

    def _perturb(self, plan_px: Tensor) -> Tensor:
        """Shift each predicted keypoint by 1-5 px (random direction) with probability 0.5 (Sec. 3.3)."""
        c = self.config
        shift = torch.empty(plan_px.shape[:-1], device=plan_px.device).uniform_(c.perturb_min_px, c.perturb_max_px)
        angle = torch.rand(plan_px.shape[:-1], device=plan_px.device) * 2 * torch.pi
        offset = torch.stack([angle.cos(), angle.sin()], dim=-1) * shift[..., None]
        on = (torch.rand(plan_px.shape[:-1], device=plan_px.device) < c.perturb_prob)[..., None]
        return plan_px + offset * on

    def _plan(self, batch: dict, image: Tensor, kp_hist: Tensor, training: bool) -> Tensor:
        """System 1's keypoint condition, normalised and flat (B, plan_dim): see ActionFlow."""
        c = self.config
        if c.variant in ("fm", "fm_affordance"):
            return self._initial_points(batch).flatten(1)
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
        plan = self._norm_kp(plan_px)  # (B, H, len(idx), 2): System 2 predicts only idx
        current = kp_hist[:, -1, idx]  # x_t: the observed keypoints of the current step, normalised
        parts = [plan.flatten(1)]
        if c.condition_current_keypoints:
            if c.displacement:  # the plan as its motion from x_t, in System 2's own units
                parts = [((plan - current[:, None]) / c.keypoint_motion_scale).flatten(1)]
            parts.insert(0, current.flatten(1))
        if c.uses_env_state:
            parts.append(self._initial_points(batch).flatten(1))
        return torch.cat(parts, dim=-1)

    @torch.no_grad()
    def _sample_plan(self, batch: dict, image: Tensor, kp_hist: Tensor, training: bool) -> Tensor:
        """(B, H, K, 2) pixels: one System 2 sample per row. In stage-2 training System 2's condition of
        a frame is computed once (System2ConditionCache) and a fresh plan sampled from it every visit."""
        c = self.config
        if training and "index" in batch:
            if c.plan_cache_reuse > 0:
                return self._cached_plans(batch["index"], image, kp_hist)
            if c.cache_system2_condition:
                cond = self._cond_cache.get(batch["index"], image, kp_hist, self.keypoint_flow.condition)
                return self._denorm_kp(self.keypoint_flow.sample_from(cond, kp_hist[:, -1]))
        return self._denorm_kp(self.keypoint_flow.sample(image, kp_hist))

    @torch.no_grad()
    def _cached_plans(self, index: Tensor, image: Tensor, kp_hist: Tensor) -> Tensor:
        """(B, H, K, 2) pixels: System 2's plans for the frames `index` (dataset indices), each sampled
        once and then reused `plan_cache_reuse` times; only the stale ones are sampled, in one batch."""
        index = index.reshape(-1).long().cpu()
        n = int(index.max()) + 1
        if self._plan_cache is None or len(self._plan_cache) < n:
            grow = max(n, 2 * len(self._plan_cache) if self._plan_cache is not None else n)
            cache = torch.zeros(grow, *self.keypoint_flow.sample_shape, device=image.device)
            uses = torch.zeros(grow, dtype=torch.long)
            if self._plan_cache is not None:
                cache[: len(self._plan_cache)] = self._plan_cache
                uses[: len(self._plan_uses)] = self._plan_uses
            self._plan_cache, self._plan_uses = cache, uses
        stale = self._plan_uses[index] <= 0
        if stale.any():
            rows = stale.nonzero().squeeze(1).to(image.device)
            self._plan_cache[index[stale].to(image.device)] = self._denorm_kp(
                self.keypoint_flow.sample(image[rows], kp_hist[rows]))
            self._plan_uses[index[stale]] = self.config.plan_cache_reuse + 1
        self._plan_uses[index] -= 1
        return self._plan_cache[index.to(image.device)].clone()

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
            loss = self.keypoint_flow.loss(image, kp_hist[:, :, idx], future, mask, reduction)
            return loss, {"loss_keypoints": loss.mean().item()}
        plan = self._plan(batch, image, kp_hist, training=True)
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
        image = self._current(batch, self.config.image_key)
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
        image = self._current(batch, c.image_key)
        kp_hist = self._kp_hist(batch)
        plan = self._plan(batch, image, kp_hist, training=False)
        state = self._history(batch, OBS_STATE, 2) if c.state_dim else None
        aff = self._affordance(batch) if c.variant == "fm_affordance" else None
        return self.action_flow.sample(self.action_flow.condition(image, state, plan, aff))

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        if len(self._action_queue) == 0:
            chunk = self.predict_action_chunk(batch)[:, : self.config.n_action_steps]
            self._action_queue.extend(chunk.transpose(0, 1))
        else:  # keep the observation history current between chunks
            batch = self._unflatten(batch)
            if OBS_KEYPOINTS in batch:
                self._history(batch, OBS_KEYPOINTS, 3)
            if self.config.state_dim:
                self._history(batch, OBS_STATE, 2)
        return self._action_queue.popleft()
