"""Screening System 1's training options on validation rollouts of the seen tools only (one seed).

    python benchmarks/screen_system1.py --dataset data/toolhit64_630 --out outputs/benchmark630 \\
        --candidates default,shift4,no_image --json benchmarks/results/screen_system1.json

Each candidate is the benchmark's FORGE run (`forge_full`: System 1 told x_t, the plan and the initial
points, on the shared System 2 `stage1`) with the flags in CANDIDATES added, trained --steps on the seen
tools (forge-benchmark's own `train`, in the same --out, so its stage1 is the benchmark's), then every
--save-freq checkpoint rolled out --validate-episodes times per seen tool x setting from --validate-seed:
new scenes of the tools it trained on. The test tools are never rolled out here; the winner is picked
from these numbers alone. Per candidate: the validation curve with 95 % intervals, its best and last
checkpoint, and whether the last lies inside the best's interval (`holds`: the curve does not fall).
Resumable: a finished run or evaluation is skipped (forge-benchmark's rules); the JSON is updated after
every candidate, under a lock, so that two processes with disjoint --candidates can share it once stage 1
is trained (`--stage1-only` first: two processes must not both start it).
"""

from __future__ import annotations

import argparse
import fcntl
import json
import os
import sys
from pathlib import Path

from tqdm import tqdm

from lerobot_forge.spec import SEEN_TOOLS
from lerobot_policy_forge.benchmark.cli import parse_args as benchmark_args
from lerobot_policy_forge.benchmark.results import cells
from lerobot_policy_forge.benchmark.runner import evaluate, last_step, train
from lerobot_policy_forge.benchmark.spec import BenchmarkError, Method, Run, runs
from lerobot_policy_forge.benchmark.stats import rate

# flags added to the benchmark's forge_full run (its System 1 condition is spelled out there)
CANDIDATES: dict[str, list[str]] = {
    "default": [],
    "shift4": ["--policy.action_shift_augment=4"],  # DP's crop of 7/8 of the side moves the image by up to 4 px at 64 px
    "no_image": ["--policy.action_use_image=false"],
    "drift": ["--policy.perturb_mode=drift"],
    "weight_decay": ["--policy.optimizer_weight_decay=0.01"],
    "shift4_drift": ["--policy.action_shift_augment=4", "--policy.perturb_mode=drift"],
}


def parse() -> tuple[argparse.Namespace, argparse.Namespace]:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--dataset", required=True, help="a forge-build-sim --root (DIR_seen beside it)")
    p.add_argument("--out", required=True, help="forge-benchmark's --out: its stage1 is reused or trained there")
    p.add_argument("--candidates", default=",".join(CANDIDATES), help=f"comma list of {', '.join(CANDIDATES)}")
    p.add_argument("--steps", type=int, default=8000, help="System 1's steps (System 2: twice, as the benchmark's)")
    p.add_argument("--save-freq", type=int, default=2000, help="checkpoint (and validation) every N steps")
    p.add_argument("--validate-episodes", type=int, default=10, help="rollouts per seen tool x setting per checkpoint")
    p.add_argument("--validate-seed", type=int, default=2000, help="lerobot-eval --seed of the validation rollouts")
    p.add_argument("--seed", type=int, default=1000, help="training seed (System 2's and every candidate's)")
    p.add_argument("--json", type=Path, default=Path("benchmarks/results/screen_system1.json"))
    p.add_argument("--stage1-only", action="store_true", help="train the shared System 2 and stop")
    a = p.parse_args()
    names = [c.strip() for c in a.candidates.split(",") if c.strip()]
    bad = [c for c in names if c not in CANDIDATES]
    if not names or bad:
        p.error(f"--candidates {a.candidates!r}: choose from {', '.join(CANDIDATES)}")
    a.names = names
    fractions = ",".join(str(s / a.steps) for s in range(a.save_freq, a.steps, a.save_freq))
    b = benchmark_args(["--dataset", a.dataset, "--out", a.out, "--steps", str(a.steps), "--save-freq", str(a.save_freq),
                        "--train-seed", str(a.seed), "--validate-seed", str(a.validate_seed), "--curve", fractions,
                        "--validate-episodes", str(a.validate_episodes)])
    if b.repo_id is None:
        splits = json.loads((b.dataset / "meta" / "toolhit_splits.json").read_text())
        b.repo_id = splits["split_datasets"]["seen"]["repo_id"].removesuffix("_seen")
    return a, b


def curve_of(name: str, a, b) -> dict:
    method = Method(name, f"screen_{name}", list(SEEN_TOOLS))
    steps = list(range(a.save_freq, a.steps + 1, a.save_freq))
    points = []
    for step in tqdm(steps, desc=f"{name}: validation", leave=False):
        cs = [c for tool in SEEN_TOOLS for c in cells(evaluate(method, tool, b, run=method.run,
                                                               step=None if step == a.steps else step,
                                                               episodes=a.validate_episodes, kind="val"), tool)]
        points.append({"step": step, **rate(sum(c["successes"] for c in cs), sum(c["n"] for c in cs)), "cells": cs})
    best = max(points, key=lambda p: (p["successes"], p["step"]))
    last = points[-1]
    return {"flags": CANDIDATES[name], "points": points, "best_step": best["step"], "last_step": last["step"],
            "holds": best["ci95"][0] <= last["rate"],
            "rule": "holds: the last checkpoint's validation rate inside the 95 % interval of the best one's"}


def update(path: Path, header: dict, name: str | None = None, result: dict | None = None) -> dict:
    """Read-modify-write of the screen's JSON under an exclusive lock: the header, and one candidate."""
    path.parent.mkdir(parents=True, exist_ok=True)
    lock = os.open(path.parent, os.O_RDONLY)  # the folder's lock: no lock file left beside the results
    try:
        fcntl.flock(lock, fcntl.LOCK_EX)
        out = json.loads(path.read_text()) if path.exists() else {}
        if out and out.get("dataset", {}).get("sha256") != header["dataset"].get("sha256"):
            sys.exit(f"error: {path} holds a screen of another build; pass another --json")
        out.update(header)
        out.setdefault("candidates", {})
        if name is not None:
            out["candidates"][name] = result
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(out, indent=1))
        tmp.replace(path)
    finally:
        os.close(lock)  # releases the lock
    return out


def main() -> None:
    a, b = parse()
    from forge_datasets.dataset_format import dataset_identity

    base = runs(b.out, b.preset, b.keypoint_history, b.keypoint_shift, b.keypoint_steps)
    header = {"what": "System 1 candidates, one seed, validation rollouts of the seen tools only",
              "dataset": dataset_identity(b.dataset, b.repo_id), "seed": a.seed, "steps": a.steps,
              "stage1_steps": b.stage1_steps, "batch_size": b.batch_size, "validate_episodes": a.validate_episodes,
              "validate_seed": a.validate_seed, "base": "forge_full", "base_flags": base["forge_full"].flags[-2:]}
    update(a.json, header)
    try:
        train(base["stage1"], b)
        if a.stage1_only:
            return
        for name in a.names:
            run = Run(f"screen_{name}", "seen", [*base["forge_full"].flags, *CANDIDATES[name]], ["stage1"], a.seed)
            train(run, b)
            c = {**curve_of(name, a, b), "trained_steps": last_step(b.out / "runs" / run.name)}
            update(a.json, header, name, c)
            print(f"{name}: " + ", ".join(f"{p['step']}: {p['successes']}/{p['n']}" for p in c["points"])
                  + f"; best {c['best_step']}, last {'holds' if c['holds'] else 'falls'}", flush=True)
    except BenchmarkError as e:
        sys.exit(f"error: {e}")
    except KeyboardInterrupt:
        sys.exit("interrupted: rerun the same command to continue")


if __name__ == "__main__":
    main()
