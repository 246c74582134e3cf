"""forge vs LeRobot's diffusion (and ACT): select_action latency and training samples/s, same data, same machine.

    python benchmarks/policy_speed.py [--root DIR --repo-id ID] [--batch 64] [--out benchmarks/results/policy_speed.json]

Without --root it builds a 2-episode 128x128 ToolHit dataset first (forge-build-sim). Latency of
select_action (with the policy's processors), one observation at a time as lerobot-eval calls it:
"per step" is the mean over all calls, "per chunk" that amortised over the n_action_steps calls one
chunk serves (per step x n_action_steps), "max call" the slowest single call. Training: forward + backward + AdamW step on batches of `--batch`
taken from the dataset by LeRobot's own loader (delta timestamps of each policy), excluding the data
loading, which is reported apart (decoded samples/s with each policy's observation window).
LeRobot 0.6.1 defaults for the baselines, offline ResNet18 (no pretrained weights); diffusion with DDIM-10.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import torch  # noqa: E402
from lerobot.configs.types import FeatureType  # noqa: E402
from lerobot.datasets.factory import resolve_delta_timestamps  # noqa: E402
from lerobot.datasets.lerobot_dataset import LeRobotDataset  # noqa: E402
from lerobot.policies.act.configuration_act import ACTConfig  # noqa: E402
from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig  # noqa: E402
from lerobot.policies.factory import get_policy_class, make_pre_post_processors  # noqa: E402
from lerobot.utils.feature_utils import dataset_to_policy_features  # noqa: E402

from lerobot_forge.configuration_forge import ForgeConfig  # noqa: E402
from lerobot_forge.presets import policy_kwargs  # noqa: E402


def configs(features, stage1_dir: Path) -> dict:
    inputs = {k: v for k, v in features.items() if v.type is not FeatureType.ACTION}
    outputs = {k: v for k, v in features.items() if v.type is FeatureType.ACTION}
    base_inputs = {k: v for k, v in inputs.items()  # the inputs the paper gives every baseline
                   if k in ("observation.state", "observation.environment_state", "observation.images.agentview")}
    common = {"output_features": outputs, "device": "cpu"}
    out = {
        "diffusion": DiffusionConfig(input_features=base_inputs, pretrained_backbone_weights=None,
                                     noise_scheduler_type="DDIM", num_inference_steps=10, crop_shape=(112, 112), **common),
        "act": ACTConfig(input_features=base_inputs, pretrained_backbone_weights=None, chunk_size=8, n_action_steps=8, **common),
    }
    # System 2's motion scale sets no cost: a fixed one (lerobot-train computes it from the dataset)
    scale = {"keypoint_motion_scale": 0.1}
    for preset in ("cpu", "paper"):
        s1 = ForgeConfig(stage="keypoints", input_features=inputs, **common, **scale, **policy_kwargs(preset))
        get_policy_class("forge")(s1).save_pretrained(stage1_dir / preset)
        # no cache at all: System 2's image condition computed and its plan sampled for every batch, the
        # compute-only worst case (the two batches below repeat, so a cache would hit every time)
        out[f"forge_{preset}"] = ForgeConfig(stage="actions", keypoint_model_path=str(stage1_dir / preset),
                                             plan_cache_reuse=0, cache_system2_condition=False,
                                             input_features=inputs, **common, **policy_kwargs(preset))
    # forge_cpu loading a one-step window of every observation key (how LeRobot loads any history)
    out["forge_cpu_window1"] = out["forge_cpu"]
    out["forge_cpu_stage1"] = ForgeConfig(stage="keypoints", input_features=inputs, **common, **scale,
                                          **policy_kwargs("cpu"))
    out["forge_cpu_fm"] = ForgeConfig(stage="actions", variant="fm", input_features=inputs, **common,
                                      **policy_kwargs("cpu"))
    return out


def measure(name, cfg, root, repo_id, batch_size, chunks, train_steps):
    meta_ds = LeRobotDataset(repo_id, root=root)
    delta = resolve_delta_timestamps(cfg, meta_ds.meta)
    if name.endswith("_window1"):  # the same policy loading a one-step window of every observation key
        delta = {**(delta or {}), **{k: [0.0] for k in meta_ds.meta.features if k.startswith("observation.")}}
    ds = LeRobotDataset(repo_id, root=root, delta_timestamps=delta)
    policy = get_policy_class(cfg.type)(cfg)
    pre, post = make_pre_post_processors(cfg, dataset_stats=meta_ds.meta.stats)
    loader = torch.utils.data.DataLoader(ds, batch_size=batch_size, shuffle=True, num_workers=0, drop_last=False)
    t = time.perf_counter()
    batches = [next(iter(loader)) for _ in range(2)]
    load_s = (time.perf_counter() - t) / sum(len(b["index"]) for b in batches)
    # training compute: forward + backward + step
    opt = torch.optim.AdamW(policy.get_optim_params(), lr=1e-4)
    policy.train()
    times = []
    for i in range(train_steps + 1):
        b = pre(dict(batches[i % 2]))
        t = time.perf_counter()
        loss, _ = policy.forward(b)
        opt.zero_grad()
        loss.backward()
        opt.step()
        if i:  # the first step warms up
            times.append(time.perf_counter() - t)
    n = len(batches[0]["index"])
    train_sps = n * len(times) / sum(times)
    res = {"train_samples_per_s": train_sps, "data_samples_per_s": 1.0 / load_s, "batch": n,
           "params_M": sum(p.numel() for p in policy.parameters()) / 1e6}
    if getattr(cfg, "stage", "actions") == "keypoints":  # System 2 alone predicts no actions
        print(f"{name:14s} train {train_sps:7.1f} samples/s  data {res['data_samples_per_s']:6.1f} samples/s", flush=True)
        return res
    # inference: one env observation at a time, as lerobot-eval does
    policy.eval()
    policy.reset()
    frame = meta_ds[0]
    obs = {k: v.unsqueeze(0) for k, v in frame.items() if k.startswith("observation") and "future" not in k}
    steps = chunks * cfg.n_action_steps
    per_call = []
    with torch.no_grad():
        policy.select_action(pre(dict(obs)))  # warm-up
        policy.reset()
        for _ in range(steps):
            t = time.perf_counter()
            post(policy.select_action(pre(dict(obs))))
            per_call.append(time.perf_counter() - t)
    per_step = sum(per_call) / len(per_call)
    res.update({"per_chunk_ms": 1000 * per_step * cfg.n_action_steps, "per_step_ms": 1000 * per_step,
                "max_call_ms": 1000 * max(per_call), "n_action_steps": cfg.n_action_steps})
    print(f"{name:14s} chunk {res['per_chunk_ms']:9.1f} ms  step {res['per_step_ms']:8.1f} ms  "
          f"max call {res['max_call_ms']:8.1f} ms  "
          f"train {train_sps:7.1f} samples/s  data {res['data_samples_per_s']:6.1f} samples/s  "
          f"{res['params_M']:.1f}M params", flush=True)
    return res


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--root", type=Path)
    p.add_argument("--repo-id", default="local/toolhit_bench")
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--chunks", type=int, default=3)
    p.add_argument("--train-steps", type=int, default=2)
    p.add_argument("--only", default="", help="comma list of policies to run (default: all)")
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/policy_speed.json"))
    args = p.parse_args()
    torch.set_num_threads(os.cpu_count() or 1)
    tmp = Path(tempfile.mkdtemp(prefix="forge_bench_"))
    root = args.root
    if root is None:
        from forge_datasets.build_sim import SimBuilder

        root = tmp / "toolhit"
        b = SimBuilder(["hammer"], [1], 2, root, args.repo_id, image_size=128)
        b.plan()
        b.assemble()
    features = dataset_to_policy_features(LeRobotDataset(args.repo_id, root=root).meta.features)
    results = {}
    for name, cfg in configs(features, tmp / "stage1").items():
        if args.only and name not in args.only.split(","):
            continue
        results[name] = measure(name, cfg, root, args.repo_id, args.batch, args.chunks, args.train_steps)
    if "diffusion" in results:
        d = results["diffusion"]
        for _name, r in results.items():
            if "per_chunk_ms" not in r:
                continue
            r["chunk_speedup_vs_diffusion"] = d["per_chunk_ms"] / r["per_chunk_ms"]
            r["train_speedup_vs_diffusion"] = r["train_samples_per_s"] / d["train_samples_per_s"]
    if args.only and args.out.exists():  # a subset of rows: keep the file's other rows
        results = {**json.loads(args.out.read_text())["results"], **results}
    out = {"results": results, "machine": f"{platform.machine()} {os.cpu_count()} cores, torch {torch.__version__}",
           "image": "128x128", "batch": args.batch}
    print(json.dumps({k: {m: round(v, 3) for m, v in r.items()} for k, r in results.items()}, indent=1))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
