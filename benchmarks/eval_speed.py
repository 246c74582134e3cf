"""How fast forge-benchmark's evaluations run: its own lerobot-eval command of one checkpoint on one tool
(every setting), once per --batch-sizes, nothing else running.

    python benchmarks/eval_speed.py --policy OUT/runs/forge/checkpoints/last/pretrained_model \
        [--tool book] [--episodes 20] [--batch-sizes 1,10] [--out benchmarks/results/eval_speed.json]

The same scenes at every batch size (lerobot-eval seeds episode i with --seed + i whatever the batch),
so only the speed and the policy's own sampling noise differ. Reported per call: wall clock (start-up
included), lerobot-eval's own rollout clock (eval_s) and per rollout. A batch of envs is stepped until
its last episode ends, and ToolHit episodes end at a strike, a drop or a wrong-part contact, so a large
batch steps finished envs (auto-reset) while it waits; the policy's share of a step is small on a CPU.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from lerobot_policy_forge.benchmark.runner import eval_command  # noqa: E402


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--policy", type=Path, required=True, help="a pretrained_model folder (forge-benchmark's runs)")
    p.add_argument("--tool", default="book")
    p.add_argument("--episodes", type=int, default=20, help="rollouts per setting")
    p.add_argument("--settings", default="1,2,3")
    p.add_argument("--batch-sizes", default="1,10")
    p.add_argument("--seed", type=int, default=1000)
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/eval_speed.json"))
    args = p.parse_args(argv)
    if not (args.policy / "config.json").exists():
        raise SystemExit(f"--policy {args.policy} has no config.json; give a checkpoint's pretrained_model folder")
    settings = [int(s) for s in args.settings.split(",")]
    rows = []
    for batch in [int(b) for b in args.batch_sizes.split(",")]:
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "eval"
            cmd = eval_command(args.policy, args.tool, args.episodes, args.seed, out, settings, batch)
            t = time.perf_counter()
            done = subprocess.run(cmd, capture_output=True, text=True)
            wall = time.perf_counter() - t
            if done.returncode != 0 or not (out / "eval_info.json").exists():
                raise SystemExit(f"lerobot-eval failed (exit {done.returncode}): {done.stderr[-2000:]}")
            overall = json.loads((out / "eval_info.json").read_text())["overall"]
            videos = len(list(out.rglob("*.mp4")))
            shutil.rmtree(out)
        row = {"batch_size": batch, "rollouts": overall["n_episodes"], "wall_s": round(wall, 1),
               "eval_s": round(overall["eval_s"], 1), "eval_s_per_rollout": round(overall["eval_s"] / overall["n_episodes"], 3),
               "wall_s_per_rollout": round(wall / overall["n_episodes"], 3), "videos": videos,
               "success": round(overall["pc_success"] / 100, 3)}
        rows.append(row)
        print(f"batch {batch:>3}: {row['rollouts']} rollouts in {row['wall_s']} s wall ({row['eval_s']} s of rollouts, "
              f"{row['eval_s_per_rollout']} s each; {videos} videos), success {row['success']}", flush=True)
    # the checkpoint as its run names it (runs/RUN/checkpoints/STEP/pretrained_model), no local path
    result = {"policy": "/".join(args.policy.resolve().parts[-5:]), "tool": args.tool, "settings": settings, "episodes_per_setting": args.episodes,
              "seed": args.seed, "rows": rows,
              "machine": {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
                          "python": platform.python_version()}}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
