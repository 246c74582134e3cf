"""What ToolHit scores for policies that should not succeed, and for one that should.

    python benchmarks/chance_rates.py --seeds 20        # writes benchmarks/results/chance_rates.json

For every tool x setting, `--seeds` episodes each (evaluation-range seeds, disjoint from the
builders' training seeds) of:
  random          uniform random actions in [-1, 1]^7 (gripper included)
  random_closed   uniform random arm actions, gripper closed
  open_gripper    [0, 0, 0, 0, 0, 0, -1] every step: the tool is dropped
  wrong_part      the scripted striker brings a boundary point >= 6 cm from the designated one
                  down onto the cube (seeds whose tool has no such point are skipped, and counted)
  designated      the scripted striker with the designated hitting point
Camera off (the scoring does not depend on it). Rates with 95 % Wilson intervals.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from gym_toolhit import SETTINGS, TOOLS, ToolHitEnv
from gym_toolhit.scripted import far_hit_index, run_strike
from lerobot_policy_forge.benchmark.stats import fmt, rate

POLICIES = ("random", "random_closed", "open_gripper", "wrong_part", "designated")
EVAL_SEED0 = 1_000_000_000  # forge-build-sim's seeds are < 10^9 (build_sim.group_seed)


def episode(env: ToolHitEnv, policy: str, seed: int, rng: np.random.Generator) -> dict | None:
    env.reset(seed=seed)
    if policy in ("designated", "wrong_part"):
        other = None
        if policy == "wrong_part":
            other = far_hit_index(env)
            if other is None:
                return None
        info = run_strike(env, max_steps=200, use_hit_index=other)
        return {k: bool(info[k]) for k in ("is_success", "tool_dropped", "wrong_part_contact")}
    info = {}
    for _ in range(200):
        if policy == "open_gripper":
            a = np.array([0, 0, 0, 0, 0, 0, -1.0])
        else:
            a = rng.uniform(-1, 1, 7)
            if policy == "random_closed":
                a[6] = 1.0
        _, _, terminated, truncated, info = env.step(a.astype(np.float32))
        if terminated or truncated:
            break
    return {k: bool(info[k]) for k in ("is_success", "tool_dropped", "wrong_part_contact")}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, default=20, help="episodes per tool, setting and policy")
    p.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "chance_rates.json")
    args = p.parse_args()
    rows, start = {}, time.perf_counter()
    for tool in TOOLS:
        for setting in SETTINGS:
            env = ToolHitEnv(tool=tool, setting=setting, obs_type="agent_pos")
            for policy in POLICIES:
                rng = np.random.default_rng(7)
                res, skipped, seed = [], 0, EVAL_SEED0
                with tqdm(total=args.seeds, desc=f"{tool} S{setting} {policy}", leave=False) as bar:
                    while len(res) < args.seeds:
                        r = episode(env, policy, seed, rng)
                        seed += 1
                        if r is None:
                            skipped += 1
                            if skipped > 20 * args.seeds:
                                break
                            continue
                        res.append(r)
                        bar.update()
                rows[f"{tool}/{setting}/{policy}"] = {
                    "tool": tool, "setting": setting, "policy": policy, "skipped_seeds": skipped,
                    **rate(sum(r["is_success"] for r in res), len(res)),
                    "tool_dropped": sum(r["tool_dropped"] for r in res),
                    "wrong_part_contact": sum(r["wrong_part_contact"] for r in res),
                }
            env.close()
    totals = {}
    for policy in POLICIES:
        sel = [r for r in rows.values() if r["policy"] == policy]
        k, n = sum(r["successes"] for r in sel), sum(r["n"] for r in sel)
        totals[policy] = {**rate(k, n), "tool_dropped": sum(r["tool_dropped"] for r in sel),
                          "wrong_part_contact": sum(r["wrong_part_contact"] for r in sel),
                          "min_over_variants": min(r["rate"] for r in sel if r["n"]),
                          "max_over_variants": max(r["rate"] for r in sel if r["n"])}
    out = {"seeds_per_variant": args.seeds, "seconds": time.perf_counter() - start, "totals": totals, "rows": rows}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1))
    print(f"{'policy':14s} {'success (95% CI)':28s} {'drops':>6s} {'wrong part':>10s}  per-variant min..max")
    for policy, t in totals.items():
        print(f"{policy:14s} {fmt(t['successes'], t['n']):28s} {t['tool_dropped']:6d} {t['wrong_part_contact']:10d}"
              f"  {t['min_over_variants']:.2f}..{t['max_over_variants']:.2f}")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
