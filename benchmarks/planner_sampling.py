"""How should System 2 sample? One plan's error against its ODE steps and noise temperature.

    python benchmarks/planner_sampling.py --checkpoint RUN/checkpoints/008000/pretrained_model \
        --dataset data/toolhit64_eval [--inference-steps 1,2,4,10] [--integrator euler] \
        [--temperatures 1] [--json benchmarks/results/planner_sampling.json]

The mean of 8 System 2 samples lands closer to the recorded future than one sample does
(`forge-benchmark --table planner`), and FORGE's System 1 acts on one plan. Two knobs of the sampler
change which plan that is, not the trained network: the number of integration steps of Eq. 2's ODE, and
a temperature, starting it from T * N(0, I) instead of N(0, I) (T = 1 as trained). One Euler step from
noise x_0 gives x_0 + v(x_0, 0), and the flow-matching optimum of v at tau = 0 is E[X_1 | condition] - x_0:
one step lands on the network's estimate of the conditional mean (a point prediction, whatever the
noise), many steps on a draw from the learned distribution. For a stage-1 checkpoint and a held-out build
(the frames and the metric of the planner table: one frame in `--stride`, ADE / FDE / hitting point in
px against copying x_t) this prints and writes one plan's error for every (steps, temperature), per
tool and for the seen / unseen tools. It changes nothing in the policy: it measures what to choose
(`--policy.keypoint_inference_steps`, docs/policy.md).
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

import numpy as np
import torch

from forge_datasets.dataset_format import write_json_atomic
from lerobot_forge.flow_matching import integrate
from lerobot_policy_forge.benchmark.planner_metric import baselines, errors, load_frames, summarise


@torch.no_grad()
def plans_at(policy, frames: dict, temperature: float, seed: int = 0, steps: int | None = None,
             integrator: str | None = None, batch: int = 256) -> np.ndarray:
    """(N, H, K, 2) px: one System 2 plan per frame, its ODE started from temperature * N(0, I) and
    integrated in `steps` steps of `integrator` (the checkpoint's own when None)."""
    flow, idx = policy.keypoint_flow, policy.config.track_indices
    g = torch.Generator().manual_seed(seed)
    out = []
    for i in range(0, len(frames["images"]), batch):
        img = frames["images"][i: i + batch].to(torch.float32)
        hist = policy._norm_kp(torch.from_numpy(frames["hist"][i: i + batch])[:, :, idx])
        cond = flow.condition(img, hist)
        shape = (len(img), *flow.sample_shape)
        noise = temperature * torch.randn(shape, generator=g)
        x = integrate(lambda x, t: flow.velocity(x, t, cond), shape, steps or flow.inference_steps,  # noqa: B023 (called inside this iteration)
                      integrator or flow.cfg.integrator, noise=noise)
        out.append(policy._denorm_kp(flow.from_flow(x, hist[:, -1])).numpy())
    return np.concatenate(out)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", type=Path, required=True, help="a stage-1 pretrained_model folder")
    p.add_argument("--dataset", type=Path, required=True, help="a held-out build (forge-build-sim --seed-offset 50000)")
    p.add_argument("--inference-steps", default="1,2,4,10", help="comma-separated ODE step counts (1,2,4,10)")
    p.add_argument("--temperatures", default="1", help="comma-separated noise scales, e.g. 1,0.7,0.5,0.3,0 (1)")
    p.add_argument("--stride", type=int, default=2, help="one frame in N, as --planner-stride (2)")
    p.add_argument("--integrator", choices=["euler", "midpoint"], default=None, help="(the checkpoint's own by default)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", type=Path, default=Path("benchmarks/results/planner_sampling.json"))
    args = p.parse_args(argv)
    try:
        temps = [float(t) for t in args.temperatures.split(",")]
        steps = [int(n) for n in args.inference_steps.split(",")]
    except ValueError:
        raise SystemExit(f"--temperatures {args.temperatures} / --inference-steps {args.inference_steps}: "
                         "comma-separated numbers (e.g. --temperatures 1,0.5 --inference-steps 1,10)") from None
    if min(steps) < 1 or min(temps) < 0:
        raise SystemExit("--inference-steps must be >= 1 and --temperatures >= 0")
    if not (args.checkpoint / "model.safetensors").exists():
        raise SystemExit(f"{args.checkpoint} has no model.safetensors: pass a checkpoint's pretrained_model folder")
    if not (args.dataset / "meta" / "info.json").exists():
        raise SystemExit(f"{args.dataset} is not a LeRobotDataset: build one with forge-build-sim --seed-offset 50000")
    from lerobot_forge.modeling_forge import ForgePolicy

    t0 = time.time()
    policy = ForgePolicy.from_pretrained(args.checkpoint)
    policy.eval()
    if policy.keypoint_flow is None:
        raise SystemExit(f"{args.checkpoint} has no System 2 (variant {policy.config.variant}): pass a forge stage-1 checkpoint")
    frames = load_frames(args.dataset, f"local/{args.dataset.name}", args.stride, policy.config.n_obs_steps)
    idx = policy.config.track_indices
    future = frames["future"][:, :, idx]
    base = {k: errors(v, future, frames["pad"]) for k, v in baselines(frames, idx).items()}
    rows = {}
    for n in steps:
        for t in temps:
            s = summarise({"one_sample": errors(plans_at(policy, frames, t, args.seed, n, args.integrator), future,
                                                frames["pad"]), **base}, frames["tool"])
            one, copy = s["one_sample"]["unseen"], s["copy"]["unseen"]
            rows[f"steps={n},T={t:g}"] = {"steps": n, "temperature": t, **s}
            print(f"{n} steps, T={t:g}: unseen one plan ADE {one['ade']:.2f} px ({one['ade'] / copy['ade']:.2f}x copy), "
                  f"hit {one['hit']:.2f} ({one['hit'] / copy['hit']:.2f}x), FDE {one['fde']:.2f}; seen ADE "
                  f"{s['one_sample']['seen']['ade']:.2f} ({s['one_sample']['seen']['ade'] / s['copy']['seen']['ade']:.2f}x)",
                  flush=True)
    out = {"command": "python benchmarks/planner_sampling.py " + " ".join(
               f"--{k.replace('_', '-')} {v}" for k, v in vars(args).items() if k != "json" and v is not None),
           "checkpoint_config": {k: getattr(policy.config, k) for k in
                                 ("keypoint_coords", "keypoint_motion_scale", "keypoint_shift_augment", "num_inference_steps", "keypoint_inference_steps", "integrator")},
           "frames": frames["frames"], "episodes": frames["episodes"], "machine": platform.machine(),
           "seconds": time.time() - t0, "plans": rows}
    args.json.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(args.json, out)
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
