"""End-to-end training speed of the benchmark's runs: lerobot-train (before) vs forge-train (after), one machine.

    python benchmarks/training_speed.py --dataset data/toolhit64 [--steps 150] [--out /tmp/speed]
                                        [--json benchmarks/results/training_speed.json]

Each of the benchmark's runs (stage 1, forge's stage 2, fm, dp: the very flags `forge-benchmark` passes,
`lerobot_policy_forge.benchmark.spec.runs`) is trained --steps steps at batch 64 twice, one after the other
on the same machine with nothing else running: `before`, LeRobot's `lerobot-train` with one loader
worker (the benchmark's trainer until this change); `after`, `forge-train` (the same loop with the dataset
held in memory, no worker). From lerobot-train's own log lines after the first --log-freq window
(warm-up): the mean update and data-wait seconds per step and the samples/s they give (batch / (update
+ data)), and samples/s from the log's wall clock. forge's stage 2 reads the `after` stage-1 checkpoint.
--modes picks one of the two; --from-step N times only the steps after N in every cpu run (stage 2
computes each frame's System 2 condition at its first visit, so its first epoch is slower than the
rest: past it, the steady state a 4000-step run spends its time in); --repeat K runs every method K
times in turn and reports the medians, and the JSON has forge's stage-2 update over fm's, repeat by
repeat (a shared machine's speed drifts from one run to the next). --paper adds the paper preset's
per-step time (ResNet18, width 512) on this machine, for the estimates in docs/benchmark.md. Prints a table and writes JSON; the JSON names the datasets by folder name, repo id,
episode count and content hash (forge_datasets.dataset_format.dataset_identity), never by a local path.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import statistics
import subprocess
import sys
from datetime import datetime
from pathlib import Path

BIN = Path(sys.executable).parent


def portable(argv: list[str]) -> list[str]:
    """The command's arguments with every absolute path shown by its last component (no local folder)."""
    out = []
    for a in argv:
        key, eq, value = a.partition("=") if a.startswith("--") and "=" in a else ("", "", a)
        out.append(key + eq + (Path(value).name if os.path.isabs(value) else value))
    return out


LINE = re.compile(r"INFO (\d{4}-\d\d-\d\d \d\d:\d\d:\d\d) .*?step:(\S+) .*?updt_s:([0-9.]+) data_s:([0-9.]+)")


def step_number(text: str) -> float:
    """lerobot-train's step field: 130, 1K, 1.5K."""
    return float(text[:-1]) * 1000 if text.endswith("K") else float(text)


def parse(log: Path, batch: int, log_freq: int, from_step: int = 0) -> dict:
    rows = [(datetime.strptime(m.group(1), "%Y-%m-%d %H:%M:%S"), float(m.group(3)), float(m.group(4)))
            for m in LINE.finditer(log.read_text(errors="replace")) if step_number(m.group(2)) > from_step]
    if len(rows) < 3:
        raise SystemExit(f"error: {log} has {len(rows)} log lines after step {from_step}; raise --steps "
                         f"(>= --from-step + 3 x --log-freq)")
    rows = rows[1:]  # the first window holds the start-up (first batch, allocations) or the step --from-step ends in
    updt = sum(r[1] for r in rows) / len(rows)
    data = sum(r[2] for r in rows) / len(rows)
    wall = (rows[-1][0] - rows[0][0]).total_seconds()
    steps = (len(rows) - 1) * log_freq
    return {"updt_s": updt, "data_s": data, "step_s": updt + data, "samples_per_s": batch / (updt + data),
            "data_share_of_update": data / updt, "wall_samples_per_s": batch * steps / wall if wall > 0 else None,
            "log_windows": len(rows)}


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--dataset", type=Path, required=True, help="a forge-build-sim --root (DIR_seen beside it)")
    p.add_argument("--steps", type=int, default=150)
    p.add_argument("--dp-steps", type=int, default=60, help="dp's steps (its step is ~5x the others')")
    p.add_argument("--log-freq", type=int, default=10)
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--methods", default="stage1,forge,fm,dp")
    p.add_argument("--from-step", type=int, default=0,
                   help="time only the steps after this one, in every run (e.g. past the first epoch, where forge's "
                        "stage 2 computes each frame's System 2 condition once: its steady state)")
    p.add_argument("--modes", default="before,after", help="before (lerobot-train), after (forge-train), or both")
    p.add_argument("--repeat", type=int, default=1,
                   help="run every method this many times, in turn, and report the medians (a shared machine drifts)")
    p.add_argument("--paper", action="store_true", help="also the paper preset (after only)")
    p.add_argument("--paper-steps", type=int, default=40, help="the paper preset's steps (per run)")
    p.add_argument("--out", type=Path, default=Path("/tmp/forge_training_speed"))
    p.add_argument("--json", type=Path, default=Path(__file__).parent / "results" / "training_speed.json")
    args = p.parse_args(argv)
    if not args.modes or not set(args.modes.split(",")) <= {"before", "after"}:
        p.error(f"--modes {args.modes!r}: a comma list of before, after")
    if args.repeat < 1:
        p.error(f"--repeat {args.repeat}: a count >= 1")
    if args.from_step < 0:
        p.error(f"--from-step {args.from_step}: a step number >= 0")
    from forge_datasets.dataset_format import dataset_identity, read_splits, split_root
    from lerobot_policy_forge.benchmark.spec import runs

    info = json.loads((args.dataset / "meta" / "info.json").read_text())
    side = info["features"]["observation.images.agentview"]["shape"][0]
    split = read_splits(args.dataset).get("split_datasets", {}).get("seen", {})
    seen = split.get("root", split_root(args.dataset, "seen"))
    repo = split.get("repo_id", "local/x_seen").removesuffix("_seen")
    modes = {"before": ("lerobot-train", 1), "after": ("forge-train", 0)}
    results: dict = {}
    todo = [(m, mode, "cpu") for m in args.methods.split(",") for mode in args.modes.split(",")]
    if args.paper:
        todo += [(m, "after", "paper") for m in ("stage1", "forge", "fm")]
    timed: dict = {}  # (preset, method, mode) -> one parse() per repeat
    run_of: dict = {}  # (preset, method, mode) -> its trainer, workers, steps
    order = sorted(todo, key=lambda x: (x[0] != "stage1", x[2] != "cpu"))
    for rep, (method, mode, preset) in ((r, x) for r in range(args.repeat) for x in order):
        out = args.out / preset
        run = runs(out, preset)[method]
        flags = [f for f in run.flags if not f.startswith("--policy.keypoint_model_path")]
        if method == "forge":
            flags.append(f"--policy.keypoint_model_path={out / 'runs' / 'stage1_after' / 'checkpoints' / 'last' / 'pretrained_model'}")
        if method == "dp":
            crop = round(side * 7 / 8)
            flags.append(f"--policy.crop_shape=[{crop},{crop}]")
        root, repo_id = (args.dataset, repo) if run.data == "full" else (seen, f"{repo}_seen")
        steps = args.paper_steps if preset == "paper" else args.dp_steps if method == "dp" else args.steps
        trainer, workers = modes[mode]
        run_dir = out / "runs" / f"{method}_{mode}"
        log = out / "logs" / f"{method}_{mode}.log"
        log.parent.mkdir(parents=True, exist_ok=True)
        subprocess.run(["rm", "-rf", str(run_dir)], check=True)
        cmd = [str(BIN / trainer), f"--dataset.repo_id={repo_id}", f"--dataset.root={root}", *flags,
               f"--steps={steps}", f"--batch_size={args.batch_size}", f"--save_freq={steps}",
               f"--log_freq={args.log_freq}", "--policy.device=cpu", "--policy.push_to_hub=false",
               "--wandb.enable=false", f"--num_workers={workers}", "--seed=1000", f"--output_dir={run_dir}"]
        if "--policy.type=forge" in flags:
            cmd.append(f"--policy.scheduler_decay_steps={steps}")
        print(f"{preset} {method} {mode}: {trainer}, {steps} steps" + (f" (repeat {rep + 1}/{args.repeat})" if args.repeat > 1 else ""),
              flush=True)
        with open(log, "w") as f:
            rc = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, env={**os.environ, "HF_HUB_OFFLINE": "1"}).returncode
        if rc != 0:
            raise SystemExit(f"error: {trainer} for {method} failed (exit {rc}); see {log}")
        timed.setdefault((preset, method, mode), []).append(
            parse(log, args.batch_size, args.log_freq, args.from_step if preset == "cpu" and method != "dp" else 0))
        run_of[(preset, method, mode)] = {"trainer": trainer, "num_workers": workers, "steps": steps}
    # the median over the repeats (a shared machine's speed drifts between runs: each repeat runs every method once)
    for (preset, method, mode), xs in timed.items():
        walls = [x["wall_samples_per_s"] for x in xs if x["wall_samples_per_s"]]
        results.setdefault(preset, {}).setdefault(method, {})[mode] = {
            **run_of[(preset, method, mode)],
            **{k: statistics.median(x[k] for x in xs)
               for k in ("updt_s", "data_s", "step_s", "samples_per_s", "data_share_of_update")},
            "wall_samples_per_s": statistics.median(walls) if walls else None, "log_windows": xs[0]["log_windows"],
            **({"repeats": xs} if len(xs) > 1 else {})}
    # stage 2's update against fm's, repeat by repeat (the aim: <= 1.1x)
    over_fm: dict = {}
    for (preset, method, mode), xs in timed.items():
        fm = timed.get((preset, "fm", mode))
        if method == "forge" and fm:
            ratios = [a["updt_s"] / b["updt_s"] for a, b in zip(xs, fm, strict=False)]
            over_fm.setdefault(preset, {})[mode] = {"median": statistics.median(ratios), "repeats": ratios}
    print(f"\n{'preset':6} {'run':7} {'mode':7} {'updt_s':>7} {'data_s':>7} {'samples/s':>9} {'wall smp/s':>10} {'speed-up':>8}")
    for preset, by in results.items():
        for method, r in by.items():
            if "before" in r and "after" in r:
                r["speedup"] = r["after"]["samples_per_s"] / r["before"]["samples_per_s"]
            for mode, x in r.items():
                if mode == "speedup":
                    continue
                sp = f"{r['speedup']:.2f}x" if mode == "after" and "speedup" in r else ""
                wall = f"{x['wall_samples_per_s']:.0f}" if x["wall_samples_per_s"] else "--"
                print(f"{preset:6} {method:7} {mode:7} {x['updt_s']:7.3f} {x['data_s']:7.3f} {x['samples_per_s']:9.0f} "
                      f"{wall:>10} {sp:>8}")
    for preset, by in over_fm.items():
        for mode, r in by.items():
            print(f"{preset} {mode}: forge's stage-2 update / fm's: {r['median']:.2f}x "
                  f"(repeats: {', '.join(f'{x:.2f}' for x in r['repeats'])})")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({
        "command": "python benchmarks/training_speed.py " + " ".join(portable(argv if argv is not None else sys.argv[1:])),
        "dataset": dataset_identity(args.dataset, repo), "dataset_seen": dataset_identity(seen, f"{repo}_seen"),
        "machine": f"{platform.machine()} {os.cpu_count()} cores", "image_size": side, "batch_size": args.batch_size,
        "dataset_frames": info["total_frames"], "from_step": args.from_step, "repeat": args.repeat, "results": results,
        "forge_over_fm_update": over_fm}, indent=1))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
