"""Soak ToolHit-v0: full-length random-action episodes for every tool and setting, camera off.

    python benchmarks/soak.py [--episodes 100] [--workers 2] [--out benchmarks/results/soak.json]

Checks per episode: no NaN in the state, no MuJoCo warning (instability, contact or constraint
overflow), the tool never flies away (> 1 m from the hand or below the floor); records how often
the random policy drops the tool or hits the target, and the process RSS before and after.
Random actions keep the gripper closed half of the time only when --open-gripper is given.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import mujoco
import numpy as np


def soak_one(job: tuple[str, int, int, bool]) -> dict:
    from gym_toolhit import ToolHitEnv

    tool, setting, episodes, open_gripper = job
    env = ToolHitEnv(tool=tool, setting=setting, obs_type="agent_pos", max_episode_steps=200)
    rng = np.random.default_rng(setting)
    out = {"tool": tool, "setting": setting, "episodes": episodes, "steps": 0, "nan": 0, "warnings": 0,
           "flew_off": 0, "dropped": 0, "success": 0}
    rss = []
    t = time.perf_counter()
    for ep in range(episodes):
        env.reset(seed=ep)
        while True:
            a = rng.uniform(-1, 1, 7)
            if not open_gripper:
                a[6] = 1.0
            obs, _, terminated, truncated, info = env.step(a)
            out["steps"] += 1
            d = env.data
            if not (np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all() and np.isfinite(obs["agent_pos"]).all()):
                out["nan"] += 1
                break
            tool_pos = d.xpos[env.tool_body]
            if np.linalg.norm(tool_pos - d.site_xpos[env.grip_site]) > 1.0 or tool_pos[2] < -0.8:
                out["flew_off"] += 1
            if terminated or truncated:
                out["dropped"] += int(info["tool_dropped"])
                out["success"] += int(info["is_success"])
                break
        out["warnings"] += int(sum(w.number for w in env.data.warning))
        if ep in (0, episodes - 1):
            rss.append(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
    out["seconds"] = time.perf_counter() - t
    out["max_rss_mb_first_episode"], out["max_rss_mb_last_episode"] = rss[0], rss[-1]
    return out


def main() -> None:
    from tqdm import tqdm

    from gym_toolhit import SETTINGS, TOOLS

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=100, help="per tool and setting")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--open-gripper", action="store_true", help="random gripper commands too (drops the tool)")
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/soak.json"))
    args = p.parse_args()
    jobs = [(t, s, args.episodes, args.open_gripper) for t in TOOLS for s in SETTINGS]
    start = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        results = list(tqdm(pool.map(soak_one, jobs), total=len(jobs), desc="tool x setting"))
    total = {k: sum(r[k] for r in results) for k in ("episodes", "steps", "nan", "warnings", "flew_off", "dropped", "success")}
    total["wall_seconds"] = time.perf_counter() - start
    total["max_rss_growth_mb"] = max(r["max_rss_mb_last_episode"] - r["max_rss_mb_first_episode"] for r in results)
    total["mujoco"] = mujoco.__version__
    for r in results:
        print(f"{r['tool']:8s} S{r['setting']}  steps {r['steps']:6d}  nan {r['nan']}  warnings {r['warnings']}  "
              f"flew_off {r['flew_off']}  dropped {r['dropped']:3d}  hits {r['success']:2d}  "
              f"rss {r['max_rss_mb_first_episode']:.0f}->{r['max_rss_mb_last_episode']:.0f} MB")
    print(json.dumps(total, indent=2))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"total": total, "per_task": results}, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    os.environ.setdefault("MUJOCO_GL", "egl")
    main()
