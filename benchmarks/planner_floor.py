"""How well can any System 2 plan? The expert's own spread, measured by re-running MPPI from the same state.

    python benchmarks/planner_floor.py [--episodes 2] [--seed-offset 50000] [--stride 4] [--branches 8]
                                       [--json benchmarks/results/planner_floor.json]

The demonstrations come from MPPI, a sampling planner: from one state of the world, two runs of it with
different random draws move the tool differently. So the recorded future X_{t+1:t+H} of a frame is one
draw from a distribution, and a keypoint planner is scored against that one draw. This script measures
the error that remains for a planner that knows *everything* (the full simulator state, the expert's
stage and its warm start, far more than System 2's image and keypoint history):

For the episodes of a held-out build (the same seeds as `forge-build-sim --seed-offset 50000 --episodes 2`:
the first `--episodes` successful MPPI demos per tool x setting, replayed bit for bit), every `--stride`-th
frame t from frame 1 on is branched: the simulator and the planner are restored to their state at t and MPPI runs H = 8
steps `--branches` times with fresh random draws. Against the recorded future (64-px keypoints, padding
past the episode's end excluded, as the planner table does):

  oracle_sample   the error of one branch: one sample from the expert's own distribution given the full state
  oracle_mean     the error of the mean of the branches: the best point prediction given the full state
  copy            x_t repeated (the no-skill baseline of `forge-benchmark --table planner`)

ADE (mean over the 8 steps and 7 points), FDE (t+8) and the hitting point's ADE, per tool and for the
seen / unseen tools, with the ratios to copy. A planner that sees less than the full state can only do
worse than oracle_mean in expectation; one that samples a calibrated distribution given less than the full
state, worse than oracle_sample. Replay check: the branch that reuses the original random draws must
reproduce the recorded future exactly (printed; the run stops if it does not). Resumes per episode
(`--work`). Camera off: keypoints are projected, not rendered.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from forge_datasets.build_sim import group_seed
from forge_datasets.dataset_format import future_keypoints, write_json_atomic
from forge_datasets.mppi import MPPIConfig, MPPIPlanner
from gym_toolhit import SETTINGS, TOOLS, ToolHitEnv
from gym_toolhit.state import restore, snapshot
from lerobot_forge.spec import HORIZON, UNSEEN_TOOLS


def run_episode(env: ToolHitEnv, planner: MPPIPlanner, seed: int) -> tuple[bool, np.ndarray, list[tuple]]:
    """plan_episode's loop (forge_datasets.mppi), with a snapshot before every action: success, the
    keypoints of the frames the dataset records (T, 7, 2) and the snapshots."""
    planner.rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed)
    planner.reset_episode()
    kps, snaps = [], []
    for _ in range(planner.cfg.max_steps):
        kps.append(obs["keypoints"].copy())
        snaps.append((snapshot(env), planner.snapshot()))
        obs, _, terminated, truncated, info = env.step(planner.act())
        if terminated or truncated:
            break
    return bool(info["is_success"]), np.stack(kps), snaps


def branch(env: ToolHitEnv, planner: MPPIPlanner, snap: tuple[dict, dict],
           rng: np.random.Generator | None) -> np.ndarray:
    """(H, 7, 2): the keypoints after each of H MPPI steps from a snapshot (env, planner), with the random
    generator `rng` (None: the snapshot's own, which continues the recorded episode); the last repeated
    after the episode ends."""
    restore(env, snap[0])
    planner.restore(snap[1], rng)
    out = []
    for _ in range(HORIZON):
        obs, _, terminated, truncated, _ = env.step(planner.act())
        out.append(obs["keypoints"].copy())
        if terminated or truncated:
            break
    return np.stack(out + [out[-1]] * (HORIZON - len(out)))


def frame_errors(plan: np.ndarray, future: np.ndarray, pad: np.ndarray) -> dict[str, float]:
    """ADE / FDE / hitting-point ADE (px) of one plan (H, 7, 2) against the recorded future, unpadded steps."""
    d = np.linalg.norm(plan - future, axis=-1)  # (H, 7)
    keep = ~pad
    return {"ade": float(d[keep].mean()), "fde": float(d[-1].mean()) if keep[-1] else float("nan"),
            "hit": float(d[keep, 0].mean())}


def measure_episode(tool: str, setting: int, seed: int, args) -> dict | None:
    env = ToolHitEnv(tool=tool, setting=setting, obs_type="agent_pos", observation_height=args.image_size,
                     observation_width=args.image_size, render_mode=None)
    planner = MPPIPlanner(env, MPPIConfig(nthread=1))
    try:
        success, kps, snaps = run_episode(env, planner, seed)
        if not success:
            return None
        future, pad = future_keypoints(kps)
        rows, replay_err = [], 0.0
        # from frame 1 on: the reset frame's kinematics are one physics step old in the env (reset ends with a
        # step), and a restore recomputes them, so a branch from frame 0 differs by ~1e-5 px
        for t in range(1, len(kps) - 1, args.stride):
            # the branch with the original draws: the recorded future, bit for bit, or the restore is wrong
            again = branch(env, planner, snaps[t], None)
            replay_err = max(replay_err, float(np.abs(again - future[t])[~pad[t]].max()))
            plans = np.stack([branch(env, planner, snaps[t], np.random.default_rng([seed, t, r]))
                              for r in range(args.branches)])
            copy = np.broadcast_to(kps[t], future[t].shape)
            rows.append({
                "t": t,
                "oracle_sample": [frame_errors(p, future[t], pad[t]) for p in plans],
                "oracle_mean": frame_errors(plans.mean(0), future[t], pad[t]),
                "copy": frame_errors(copy, future[t], pad[t]),
            })
        return {"tool": tool, "setting": setting, "seed": seed, "frames": len(kps), "rows": rows,
                "replay_max_abs_px": replay_err}
    finally:
        planner.close()
        env.close()


def summarise(episodes: list[dict]) -> dict:
    def pool(eps):
        acc = {k: {m: [] for m in ("ade", "fde", "hit")} for k in ("oracle_sample", "oracle_mean", "copy")}
        for e in eps:
            for r in e["rows"]:
                for m in ("ade", "fde", "hit"):
                    acc["oracle_sample"][m].append(np.nanmean([s[m] for s in r["oracle_sample"]]))
                    acc["oracle_mean"][m].append(r["oracle_mean"][m])
                    acc["copy"][m].append(r["copy"][m])
        out = {k: {m: float(np.nanmean(v)) for m, v in ms.items()} for k, ms in acc.items()}
        for k in ("oracle_sample", "oracle_mean"):
            out[k]["ade_ratio_to_copy"] = out[k]["ade"] / out["copy"]["ade"]
            out[k]["hit_ratio_to_copy"] = out[k]["hit"] / out["copy"]["hit"]
        out["frames"] = sum(len(e["rows"]) for e in eps)
        out["episodes"] = len(eps)
        return out

    groups = {t: [e for e in episodes if e["tool"] == t] for t in TOOLS}
    groups["seen"] = [e for e in episodes if e["tool"] not in UNSEEN_TOOLS]
    groups["unseen"] = [e for e in episodes if e["tool"] in UNSEEN_TOOLS]
    return {name: pool(g) for name, g in groups.items() if g}  # a group with no episode (e.g. --tools) is left out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=2, help="successful demos per tool x setting (2)")
    p.add_argument("--seed-offset", type=int, default=50000, help="the held-out build's --seed-offset (50000)")
    p.add_argument("--stride", type=int, default=4, help="branch every N-th frame (4)")
    p.add_argument("--branches", type=int, default=8, help="MPPI re-runs per frame (8)")
    p.add_argument("--image-size", type=int, default=64, help="keypoint pixels at this image size (64)")
    p.add_argument("--tools", default="all", help="comma-separated tools, or all")
    p.add_argument("--work", type=Path, default=Path("outputs/planner_floor"), help="per-episode results (resume)")
    p.add_argument("--json", type=Path, default=Path("benchmarks/results/planner_floor.json"))
    args = p.parse_args()
    tools = list(TOOLS) if args.tools == "all" else args.tools.split(",")
    bad = [t for t in tools if t not in TOOLS]
    if bad or args.episodes < 1 or args.stride < 1 or args.branches < 2:
        raise SystemExit(f"error: unknown tools {bad} (choose from {', '.join(TOOLS)}) or --episodes/--stride < 1 or "
                         f"--branches < 2")
    args.work.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    episodes = []
    groups = [(t, s) for t in tools for s in SETTINGS]
    for tool, setting in tqdm(groups, desc="tool x setting"):
        kept, attempt = 0, 0
        while kept < args.episodes:
            seed = group_seed(tool, setting, args.seed_offset + attempt)
            attempt += 1
            cache = args.work / f"{tool}_s{setting}_{seed}_b{args.branches}_st{args.stride}.json"
            if cache.exists():
                rec = json.loads(cache.read_text())
            else:
                rec = measure_episode(tool, setting, seed, args) or {"failed": True}
                write_json_atomic(cache, rec)
            if rec.get("failed"):
                continue
            if rec["replay_max_abs_px"] > 0:
                raise SystemExit(f"error: restoring {tool} s{setting} seed {seed} did not reproduce the recorded "
                                 f"future ({rec['replay_max_abs_px']:.3g} px): the snapshot misses some state")
            episodes.append(rec)
            kept += 1
    summary = summarise(episodes)
    for name in list(tools) + ["seen", "unseen"]:
        s = summary.get(name)
        if not s or not s["frames"]:
            continue
        print(f"{name:8s} frames {s['frames']:4d}  copy ADE {s['copy']['ade']:.2f} hit {s['copy']['hit']:.2f} | "
              f"oracle sample {s['oracle_sample']['ade']:.2f} ({s['oracle_sample']['ade_ratio_to_copy']:.2f}x) "
              f"hit {s['oracle_sample']['hit']:.2f} ({s['oracle_sample']['hit_ratio_to_copy']:.2f}x) | "
              f"oracle mean {s['oracle_mean']['ade']:.2f} ({s['oracle_mean']['ade_ratio_to_copy']:.2f}x) "
              f"hit {s['oracle_mean']['hit']:.2f} ({s['oracle_mean']['hit_ratio_to_copy']:.2f}x)")
    print(f"replay check: max |branch with the original draws - recorded future| = "
          f"{max(e['replay_max_abs_px'] for e in episodes):.3g} px")
    out = {"command": "python benchmarks/planner_floor.py " + " ".join(
               f"--{k.replace('_', '-')} {v}" for k, v in vars(args).items() if k not in ("work", "json")),
           "machine": platform.machine(), "seconds": time.time() - t0, "horizon": HORIZON,
           "summary": summary,
           "episodes": [{k: e[k] for k in ("tool", "setting", "seed", "frames", "replay_max_abs_px")} for e in episodes]}
    args.json.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(args.json, out)
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
