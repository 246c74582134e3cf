"""What a ForgePolicy reads besides its own weights: a saved config.json (and the meaning of an older
version's), System 2's weights from a stage-1 checkpoint, the displacement scale sigma from a dataset,
and the affordance images of the fm_affordance variant."""

from __future__ import annotations

import json
from pathlib import Path

import torch
from torch import Tensor, nn

from .configuration_forge import LEGACY_V1, ForgeConfig
from .spec import KEYPOINTS_FUTURE_IS_PAD, OBS_KEYPOINTS, OBS_KEYPOINTS_FUTURE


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
        cols = [OBS_KEYPOINTS, OBS_KEYPOINTS_FUTURE, KEYPOINTS_FUTURE_IS_PAD]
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


def saved_config_json(path, hub: dict | None = None) -> dict:
    """The raw config.json of a saved policy (a folder, or a Hub repo through the cache)."""
    local = Path(path) / "config.json"
    if local.exists():
        return json.loads(local.read_text())
    from huggingface_hub import hf_hub_download

    hub = {k: v for k, v in (hub or {}).items() if k != "resume_download"}
    return json.loads(Path(hf_hub_download(repo_id=str(path), filename="config.json", **hub)).read_text())


def upgrade_legacy_config(config: ForgeConfig, raw: dict) -> None:
    """A config.json saved before a field existed is filled by draccus with today's default; restore what the
    code that saved it did (version 1, no config_version: the fields version 2 added; later fields one by one)."""
    if "keypoint_history" not in raw:  # saved before the relative history: E_kp read absolute points
        config.keypoint_history = "absolute"
    if "keypoint_inference_steps" not in raw:  # saved before System 2 had its own step count: it used System 1's
        config.keypoint_inference_steps = None
    # saved before System 1's condition was a choice: the plan alone (today's default is the fuller condition)
    if "condition_current_keypoints" not in raw:
        config.condition_current_keypoints = False
    if "condition_initial_points" not in raw:
        config.condition_initial_points = False
    if "config_version" in raw:
        return
    for name, value in LEGACY_V1.items():
        setattr(config, name, value)
    config.keypoint_motion_scale = None
    config.config_version = 1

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


def load_keypoint_model(config: ForgeConfig, keypoint_flow: nn.Module, path: Path) -> None:
    """Stage 2 of a fresh training: System 2's weights from the stage-1 checkpoint `path` into
    `keypoint_flow`, after checking that the two runs agree on what System 2 is; the stage-1 run's
    coordinates (and their scale) are copied into `config`, since System 2 is used in its own."""
    from safetensors.torch import load_file

    cfg_file, weights = path / "config.json", path / "model.safetensors"
    if not weights.exists() or not cfg_file.exists():
        raise FileNotFoundError(
            f"--policy.keypoint_model_path={path} has no config.json/model.safetensors: point it at the stage-1 "
            "run's checkpoints/last/pretrained_model"
        )
    stage1 = json.loads(cfg_file.read_text())
    stage1 = {**LEGACY_V1, "keypoint_motion_scale": None, **stage1} if "config_version" not in stage1 else stage1
    if stage1.get("variant", "forge") != config.variant:
        raise ValueError(f"--policy.keypoint_model_path={path} is a stage-1 --policy.variant={stage1.get('variant')} "
                         f"model, this run is --policy.variant={config.variant}: train its own stage 1")
    for name in ("num_keypoints", "horizon", "n_obs_steps", "vision_backbone", "image_feature_dim",
                 "keypoint_feature_dim", "hidden_dim", "num_blocks", "time_embed_dim"):
        if stage1.get(name) != getattr(config, name):
            raise ValueError(f"the stage-1 model has {name}={stage1.get(name)} but this run has "
                             f"{getattr(config, name)}: set --policy.{name}={stage1.get(name)}")
    config.keypoint_coords = stage1["keypoint_coords"]
    config.keypoint_history = stage1.get("keypoint_history", "absolute")
    config.keypoint_motion_scale = stage1.get("keypoint_motion_scale")
    if config.needs_motion_scale and config.keypoint_motion_scale is None:
        raise ValueError(f"{cfg_file} says keypoint_coords=displacement but has no keypoint_motion_scale: retrain "
                         "stage 1 with this lerobot_policy_forge")
    state = load_file(str(weights))
    sub = {k.removeprefix("keypoint_flow."): v for k, v in state.items() if k.startswith("keypoint_flow.")}
    if not sub:
        raise ValueError(f"{weights} holds no System 2 (keypoint_flow) weights: is it a stage-1 forge checkpoint?")
    keypoint_flow.load_state_dict(sub, strict=True)


def affordance_images(config: ForgeConfig) -> Tensor:
    """(N, 3, S, S), row i for task `config.affordance_tasks[i]`: read from `affordance_dir` for a fresh
    training (which fills affordance_tasks), else zeros that the checkpoint's weights overwrite (a saved
    policy needs nothing but its own folder)."""
    s = config.affordance_size
    if not config.affordance_tasks:  # a fresh training (a saved policy lists its tasks in config.json)
        images, tasks = read_affordance_dir(Path(config.affordance_dir), s)
        config.affordance_tasks = tasks
        return images
    return torch.zeros(len(config.affordance_tasks), 3, s, s)


def affordance_of(batch: dict, tasks_known: list[str], images: Tensor) -> Tensor:
    """(B, 3, S, S): each sample's affordance image, found by its task string."""
    tasks = batch.get("task")
    if tasks is None:
        raise KeyError("--policy.variant=fm_affordance finds each sample's affordance image by its task string, "
                       "but the batch has no 'task': use a LeRobotDataset / env that provides it")
    if isinstance(tasks, str):
        tasks = [tasks]
    known = {t: i for i, t in enumerate(tasks_known)}
    missing = sorted({t for t in tasks if t not in known})
    if missing:
        raise KeyError(f"no affordance image for task {missing[0]!r}; the policy has images for "
                       f"{tasks_known}: add it to --policy.affordance_dir's index.json")
    return images[torch.tensor([known[t] for t in tasks], device=images.device)]
