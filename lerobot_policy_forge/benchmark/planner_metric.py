"""How well System 2 plans: its keypoint trajectories against the recorded ones, on held-out episodes.

    forge-benchmark --table planner --dataset data/toolhit --planner-dataset data/toolhit_eval --out runs/benchmark

For a stage-1 checkpoint and a LeRobotDataset of episodes no run trained on (e.g. `forge-build-sim
--seed-offset 50000`), every `stride`-th frame gets `samples` System 2 plans X^_{t+1:t+H}; the error of
a plan is the pixel distance to the recorded X_{t+1:t+H}, over the unpadded steps:

  ade         mean over the H steps and the K points (one_sample: the first sample; mean_of_n: the mean of the samples)
  fde         at t+H (frames whose t+H is inside the episode)
  hit         the hitting point alone, mean over the H steps

against plans that need no network: `copy` (x_t repeated: standing still), `constant_velocity`
(x_t + h (x_t - x_{t-1}), the history's last motion) and `linear_history` (a least-squares map from
the history's displacements to the next H, fitted on the training set: how much of the future the
keypoint history alone predicts). Whether System 2 reads its image: one sample again with each frame's image
blank, shuffled across frames, or from another tool (`one_sample_image_*`; `verdict`'s `reads_image`). Reported per tool and for the seen and unseen
tools; `planner_table` runs it for every saved checkpoint of a run (the learning curve).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from lerobot_forge.history import episode_starts
from lerobot_forge.spec import (
    KEYPOINTS_FUTURE_IS_PAD,
    OBS_KEYPOINTS,
    OBS_KEYPOINTS_FUTURE,
    TOOLS,
    UNSEEN_TOOLS,
)

METRICS = ("ade", "fde", "hit")
IMAGE_RATIO = 1.1  # System 2 reads its image when another frame's image costs it >= 10 % more ADE


def load_frames(root: Path, repo_id: str, stride: int = 2, n_obs_steps: int = 1) -> dict:
    """The evaluation frames of a dataset: images (N, 3, H, W), keypoint history (N, n_obs, K, 2) px (the
    episode's first frame repeated before its start, as LeRobot pads), future (N, H, K, 2), its pad mask
    (N, H), the previous frame's keypoints (N, K, 2) and each frame's tool."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset(repo_id, root=root)
    cols = ds.hf_dataset.with_format("numpy")
    kp_all = np.stack(cols[OBS_KEYPOINTS]).reshape(len(ds), -1, 2).astype(np.float32)
    fut_all = np.stack(cols[OBS_KEYPOINTS_FUTURE]).reshape(len(ds), -1, kp_all.shape[1], 2).astype(np.float32)
    pad_all = np.stack(cols[KEYPOINTS_FUTURE_IS_PAD]).astype(bool).reshape(len(ds), -1)
    ep = np.asarray(cols["episode_index"]).reshape(-1)
    tool = np.asarray(cols["tool_index"]).reshape(-1)
    start = episode_starts(ep)  # row of each frame's episode start
    rows = np.arange(0, len(ds), stride)
    hist_idx = np.maximum(rows[:, None] - np.arange(n_obs_steps - 1, -1, -1)[None], start[rows][:, None])
    image_key = next(k for k in ds.meta.features if k.startswith("observation.images."))
    images = torch.stack([ds[int(i)][image_key] for i in rows])
    return {"images": images, "image_key": image_key, "hist": kp_all[hist_idx], "future": fut_all[rows],
            "pad": pad_all[rows], "previous": kp_all[np.maximum(rows - 1, start[rows])],
            "tool": [TOOLS[int(t)] for t in tool[rows]], "episodes": int(len(np.unique(ep))), "frames": len(rows)}


@torch.no_grad()
def sample_plans(policy, images: torch.Tensor, hist_px: np.ndarray, samples: int, seed: int = 0,
                 batch: int = 256) -> np.ndarray:
    """(N, samples, H, K, 2) px: System 2's plans, its condition computed once per frame."""
    flow = policy.keypoint_flow
    idx = policy.config.track_indices
    g = torch.Generator().manual_seed(seed)
    out = []
    for i in range(0, len(images), batch):
        img = images[i: i + batch].to(torch.float32)
        hist = policy._norm_kp(torch.from_numpy(hist_px[i: i + batch])[:, :, idx])
        cond = flow.condition(img, hist)
        n = len(img)
        rep = cond.repeat_interleave(samples, 0)
        cur = hist[:, -1].repeat_interleave(samples, 0)
        torch.manual_seed(int(torch.randint(0, 2**31 - 1, (1,), generator=g)))
        plan = policy._denorm_kp(flow.sample_from(rep, cur))
        out.append(plan.view(n, samples, *plan.shape[1:]).numpy())
    return np.concatenate(out)


def ablated_images(frames: dict, seed: int = 0) -> dict[str, torch.Tensor]:
    """The frames' images replaced, to see whether System 2 reads them: `blank` (mid grey), `shuffled` (each
    frame gets another frame's image, one fixed permutation over all frames), `other_tool` (each frame gets
    the image of a random frame of another tool). The keypoint history is each frame's own."""
    images, tools = frames["images"], np.asarray(frames["tool"])
    rng = np.random.default_rng(seed)
    n = len(images)
    perm = rng.permutation(n)
    other = np.empty(n, dtype=int)
    for i in range(n):
        pool = np.flatnonzero(tools != tools[i])
        other[i] = rng.choice(pool) if len(pool) else i
    return {"blank": torch.full_like(images, 0.5), "shuffled": images[torch.from_numpy(perm)],
            "other_tool": images[torch.from_numpy(other)]}


def errors(plan: np.ndarray, future: np.ndarray, pad: np.ndarray) -> dict[str, np.ndarray]:
    """Per-frame ADE, FDE (NaN where t+H is padding) and hitting-point ADE of plans (N, H, K, 2), px."""
    d = np.linalg.norm(plan - future, axis=-1)  # (N, H, K)
    valid = ~pad
    ade = (d.mean(-1) * valid).sum(1) / np.maximum(valid.sum(1), 1)
    hit = (d[:, :, 0] * valid).sum(1) / np.maximum(valid.sum(1), 1)
    fde = np.where(valid[:, -1], d[:, -1].mean(-1), np.nan)
    return {"ade": ade, "fde": fde, "hit": hit}


def baselines(frames: dict, idx: list[int]) -> dict[str, np.ndarray]:
    """The plans that need no learning, (N, H, K, 2) px: copy x_t, and constant velocity."""
    cur = frames["hist"][:, -1][:, idx]
    vel = cur - frames["previous"][:, idx]
    h = frames["future"].shape[1]
    steps = np.arange(1, h + 1, dtype=np.float32)[None, :, None, None]
    return {"copy": np.repeat(cur[:, None], h, axis=1), "constant_velocity": cur[:, None] + steps * vel[:, None]}


def past_displacements(kp: np.ndarray, episode: np.ndarray, n: int) -> np.ndarray:
    """(N, n, K, 2): each frame's last n keypoint displacements x_{t-k+1} - x_{t-k}, zero before its episode."""
    start = episode_starts(episode)
    rows = np.arange(len(kp))
    return np.stack([kp[np.maximum(rows - k + 1, start)] - kp[np.maximum(rows - k, start)] for k in range(1, n + 1)], 1)


def linear_history_plans(train_root: Path, frames: dict, n: int, idx: list[int]) -> np.ndarray:
    """A stronger plan that needs no network: least squares from the last n displacements (all points
    jointly) to X_{t+1:t+H} - x_t, fitted on the training dataset's frames, applied to the held-out ones."""
    import pyarrow.parquet as pq

    cols = [OBS_KEYPOINTS, OBS_KEYPOINTS_FUTURE, KEYPOINTS_FUTURE_IS_PAD, "episode_index"]
    tables = [pq.read_table(f, columns=cols) for f in sorted((Path(train_root) / "data").glob("**/*.parquet"))]
    kp = np.concatenate([np.stack(t.column(cols[0]).to_numpy(zero_copy_only=False)) for t in tables])
    k = kp.shape[1] // 2
    kp = kp.reshape(-1, k, 2)[:, idx]
    fut = np.concatenate([np.stack(t.column(cols[1]).to_numpy(zero_copy_only=False)) for t in tables])
    fut = fut.reshape(len(kp), -1, k, 2)[:, :, idx]
    ep = np.concatenate([t.column(cols[3]).to_numpy() for t in tables])
    x = past_displacements(kp, ep, n).reshape(len(kp), -1)
    w = np.linalg.lstsq(np.c_[x, np.ones(len(x))], (fut - kp[:, None]).reshape(len(kp), -1), rcond=None)[0]
    hist = frames["hist"][:, :, idx]  # (N, n_obs, K, 2): the held-out frames' own history, padded at the start
    disp = [hist[:, -j] - hist[:, -j - 1] for j in range(1, n + 1)]
    xe = np.stack(disp, 1).reshape(len(hist), -1)
    return hist[:, -1][:, None] + (np.c_[xe, np.ones(len(xe))] @ w).reshape(len(hist), -1, len(idx), 2)


def summarise(per_frame: dict[str, dict[str, np.ndarray]], tools: list[str]) -> dict:
    """{plan: {group: {metric: mean px}}} for each tool, the seen and the unseen tools and all frames."""
    tools_arr = np.asarray(tools)
    groups = {t: tools_arr == t for t in dict.fromkeys(tools)}
    groups["seen"] = ~np.isin(tools_arr, UNSEEN_TOOLS)
    groups["unseen"] = np.isin(tools_arr, UNSEEN_TOOLS)
    groups["all"] = np.ones(len(tools_arr), dtype=bool)
    out = {}
    for name, errs in per_frame.items():
        out[name] = {g: {m: (float(np.nanmean(errs[m][sel])) if sel.any() else None) for m in METRICS} | {"frames": int(sel.sum())}
                     for g, sel in groups.items() if sel.any()}
    return out


def evaluate_checkpoint(model_dir: Path, frames: dict, samples: int = 8, seed: int = 0,
                        extra_plans: dict[str, np.ndarray] | None = None, steps: int | None = None) -> dict:
    """The planner metric of one stage-1 checkpoint (pretrained_model folder) on loaded frames, its plans
    integrated in `steps` steps (None: the checkpoint's own, --policy.keypoint_inference_steps)."""
    from lerobot_forge.modeling_forge import ForgePolicy

    policy = ForgePolicy.from_pretrained(model_dir)
    policy.eval()
    if steps is not None:
        policy.config.keypoint_inference_steps = steps
    idx = policy.config.track_indices
    hist = frames["hist"]
    if hist.shape[1] != policy.config.n_obs_steps:
        raise ValueError(f"frames were loaded with history {hist.shape[1]}, the model has n_obs_steps="
                         f"{policy.config.n_obs_steps}: load_frames(..., n_obs_steps={policy.config.n_obs_steps})")
    plans = sample_plans(policy, frames["images"], hist, samples, seed)
    future, pad = frames["future"][:, :, idx], frames["pad"]
    per_frame = {"one_sample": errors(plans[:, 0], future, pad), "mean_of_n": errors(plans.mean(1), future, pad)}
    for name, images in ablated_images(frames, seed).items():  # the same noise: only the image differs
        per_frame[f"one_sample_image_{name}"] = errors(sample_plans(policy, images, hist, samples, seed)[:, 0], future, pad)
    per_frame.update({k: errors(v, future, pad) for k, v in {**baselines(frames, idx), **(extra_plans or {})}.items()})
    return {"keypoint_coords": policy.config.keypoint_coords, "keypoint_motion_scale": policy.config.keypoint_motion_scale,
            "system2_steps": policy.keypoint_flow.inference_steps, **summarise(per_frame, frames["tool"])}


def checkpoints(run_dir: Path) -> list[tuple[int, Path]]:
    """(step, pretrained_model) of every checkpoint lerobot-train saved in a run, by step."""
    out = []
    for d in sorted((run_dir / "checkpoints").glob("[0-9]*")):
        model = d / "pretrained_model"
        if (model / "model.safetensors").exists():
            out.append((int(d.name), model))
    return out


def verdict(last: dict, ratio: float = 0.7) -> dict:
    """Does the planner plan? one sample's ADE and hitting-point error <= ratio x copying x_t, unseen tools."""
    one, copy = last["one_sample"]["unseen"], last["copy"]["unseen"]
    ade_ratio, hit_ratio = one["ade"] / copy["ade"], one["hit"] / copy["hit"]
    out = {"criterion": f"unseen tools: one sample's ADE and hitting-point ADE <= {ratio} x copying x_t",
           "ade_ratio": ade_ratio, "hit_ratio": hit_ratio, "plans": bool(ade_ratio <= ratio and hit_ratio <= ratio)}
    if "one_sample_image_shuffled" in last:  # a checkpoint measured with the image ablations
        shuffled = last["one_sample_image_shuffled"]["unseen"]["ade"] / one["ade"]
        out.update({"image_criterion": f"unseen tools: one sample's ADE with the images shuffled across frames >= "
                                       f"{IMAGE_RATIO} x with its own", "image_ratio": shuffled,
                    "reads_image": bool(shuffled >= IMAGE_RATIO)})
    return out


def planner_curve(run_dir: Path, frames: dict, cache: Path | None = None, samples: int = 8,
                  extra_plans: dict[str, np.ndarray] | None = None, steps: int | None = None) -> list[dict]:
    """The planner metric at every saved checkpoint of a stage-1 run, resumable through `cache` (a JSON
    of the steps already measured on the same frames)."""
    from tqdm import tqdm

    done = {}
    if cache is not None and cache.exists():
        done = {int(k): v for k, v in json.loads(cache.read_text()).items()}
    todo = [(s, m) for s, m in checkpoints(run_dir) if s not in done]
    for step, model in tqdm(todo, desc=f"planner metric ({run_dir.name})", unit="ckpt", disable=not todo):
        done[step] = evaluate_checkpoint(model, frames, samples, extra_plans=extra_plans, steps=steps)
        if cache is not None:
            tmp = cache.with_name(cache.name + ".tmp")
            tmp.write_text(json.dumps(done))
            tmp.replace(cache)
    return [{"step": s, **done[s]} for s in sorted(done)]
