"""MPPI demo generation speed and success per tool, and the projected time for the paper's 630 demos.

    python benchmarks/mppi_speed.py [--attempts 3] [--out benchmarks/results/mppi_speed.json]
    python benchmarks/mppi_speed.py --from-build outputs/toolhit.build   # summarise a real build's attempts

Fresh mode plans `--attempts` episodes per tool and setting (camera off, as forge-build-sim plans).
--from-build records the build by folder name, repo id, kept demos and a content hash (`build`; the
finished dataset beside it as forge_datasets.dataset_format.dataset_identity), never by a local path.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from forge_datasets.build_sim import group_seed  # noqa: E402
from forge_datasets.dataset_format import content_sha256, dataset_identity  # noqa: E402
from forge_datasets.mppi import MPPIConfig, MPPIPlanner, plan_episode  # noqa: E402
from gym_toolhit import ToolHitEnv  # noqa: E402
from lerobot_forge.spec import SETTINGS, TOOLS  # noqa: E402


def fresh(attempts: int) -> list[dict]:
    out = []
    for tool in TOOLS:
        for setting in SETTINGS:
            env = ToolHitEnv(tool=tool, setting=setting, obs_type="agent_pos")
            planner = MPPIPlanner(env, MPPIConfig())
            for a in range(attempts):
                t = time.perf_counter()
                rec = plan_episode(env, group_seed(tool, setting, 50_000 + a), planner=planner)
                out.append({"tool": tool, "setting": setting, "success": rec["success"],
                            "steps": len(rec["actions"]), "seconds": time.perf_counter() - t})
                print(f"{tool:8s} S{setting} attempt {a}: success={rec['success']} steps={len(rec['actions'])} "
                      f"{out[-1]['seconds']:.1f}s", flush=True)
            planner.close()
            env.close()
    return out


def from_build(work: Path) -> list[dict]:
    out = []
    for p in sorted(work.glob("*_s*/attempt_*.json")):
        r = json.loads(p.read_text())
        out.append({"tool": r["tool"], "setting": r["setting"], "success": r["success"],
                    "steps": len(r["actions"]), "seconds": r.get("seconds", float("nan")),
                    "tool_dropped": r.get("tool_dropped", False), "wrong_part_contact": r.get("wrong_part_contact", False)})
    return out


def build_identity(work: Path) -> dict:
    """A forge-build-sim work folder (DIR.build) without its local path: folder name, repo id, kept demos,
    attempts and the sha256 of its attempt files (seeds, actions, outcomes); the dataset DIR where it exists."""
    manifest = work / "manifest.json"
    m = json.loads(manifest.read_text()) if manifest.exists() else {}
    attempts = sorted(work.glob("*_s*/attempt_*.json"))
    kept = sum(json.loads(p.read_text())["success"] for p in attempts)
    out = {"folder": work.name, "repo_id": m.get("repo_id"), "kept_demos": kept, "attempts": len(attempts),
           "sha256": content_sha256(work, attempts)}
    dataset = work.with_name(work.name.removesuffix(".build"))
    if (dataset / "meta" / "info.json").exists():
        out["dataset"] = dataset_identity(dataset)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--attempts", type=int, default=3, help="per tool and setting, fresh mode")
    p.add_argument("--from-build", type=Path, help="a forge-build-sim work folder (DIR.build)")
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/mppi_speed.json"))
    args = p.parse_args()
    rows = from_build(args.from_build) if args.from_build else fresh(args.attempts)
    if not rows:
        raise SystemExit("no attempts found")
    per_tool = {}
    for tool in TOOLS:
        r = [x for x in rows if x["tool"] == tool]
        if not r:
            continue
        kept = sum(x["success"] for x in r)
        per_tool[tool] = {"attempts": len(r), "success_rate": kept / len(r),
                          "seconds_per_successful_demo": sum(x["seconds"] for x in r) / max(kept, 1),
                          "failures": {"dropped": sum(x.get("tool_dropped", False) for x in r),
                                       "wrong_part": sum(x.get("wrong_part_contact", False) for x in r),
                                       "timeout": sum(not x["success"] and not x.get("tool_dropped", False)
                                                      and not x.get("wrong_part_contact", False) for x in r)},
                          "per_setting": {s: f"{sum(x['success'] for x in r if x['setting'] == s)}/"
                                             f"{sum(1 for x in r if x['setting'] == s)}" for s in SETTINGS}}
    total_s = sum(x["seconds"] for x in rows)
    kept = sum(x["success"] for x in rows)
    res = {
        "mode": "from-build" if args.from_build else f"fresh, {args.attempts} per tool x setting",
        **({"build": build_identity(args.from_build)} if args.from_build else {}),
        "per_tool": per_tool,
        "attempts": len(rows), "success_rate": kept / len(rows), "planning_minutes": total_s / 60,
        "seconds_per_successful_demo": total_s / max(kept, 1),
        "projected_minutes_for_630": 630 * total_s / max(kept, 1) / 60,
        "mppi": {k: v for k, v in vars(MPPIConfig()).items() if k != "stages"},
        "machine": f"{platform.machine()} {os.cpu_count()} cores",
    }
    print(f"{'tool':10s} {'attempts':>8s} {'success':>8s} {'s/demo':>8s}  failures (drop/wrong part/timeout), per setting")
    for tool, v in per_tool.items():
        f = v["failures"]
        print(f"{tool:10s} {v['attempts']:8d} {v['success_rate']:8.0%} {v['seconds_per_successful_demo']:8.1f}  "
              f"{f['dropped']}/{f['wrong_part']}/{f['timeout']}, {v['per_setting']}")
    print(f"overall: {kept}/{len(rows)} = {res['success_rate']:.1%} success, {total_s / 60:.1f} min of planning, "
          f"{res['seconds_per_successful_demo']:.1f} s per successful demo, "
          f"projected {res['projected_minutes_for_630']:.0f} min for 630")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
