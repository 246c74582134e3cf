"""`forge-benchmark --table planner`: System 2's learning curve on held-out episodes, its JSON, table and figure.

Trains (or reuses) the benchmark's stage-1 run, measures every checkpoint it saved with
`planner_metric` on `--planner-dataset` (episodes from seeds no training build holds), and writes
benchmarks/results/benchmark_planner.json and docs/figures/planner.png; docs/benchmark.md shows the
table (report.py).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from .planner_metric import checkpoints, linear_history_plans, load_frames, planner_curve, verdict

PLANS = {"one_sample": "System 2, one sample", "mean_of_n": "System 2, mean of the samples",
         "copy": "copying x_t (no skill)", "constant_velocity": "constant velocity from the history",
         "linear_history": "linear fit on the history's displacements (training set)",
         "one_sample_image_blank": "System 2, one sample, blank grey image",
         "one_sample_image_shuffled": "System 2, one sample, images shuffled across frames",
         "one_sample_image_other_tool": "System 2, one sample, another tool's image"}


def _seeds(root: Path) -> set[int]:
    f = root / "meta" / "toolhit_episodes.jsonl"
    return {json.loads(x)["seed"] for x in f.read_text().splitlines() if x.strip()} if f.exists() else set()


def run_planner(args) -> dict:
    """Train stage 1 (resumable), measure its checkpoints, write the JSON and the figure."""
    from .runner import budget, train
    from .spec import BenchmarkError, runs

    stage1 = runs(args.out, args.preset, args.keypoint_history, args.keypoint_shift)["stage1"]
    train(stage1, args)
    run_dir = args.out / "runs" / "stage1"
    held_out = args.planner_dataset
    overlap = _seeds(held_out) & _seeds(args.dataset)  # the full build holds every training episode
    if overlap:
        raise BenchmarkError(f"--planner-dataset {held_out} holds {len(overlap)} episodes of the training build (seeds "
                             f"{sorted(overlap)[:3]}...): build it with forge-build-sim --seed-offset 50000")
    cfg = json.loads((checkpoints(run_dir)[-1][1] / "config.json").read_text())
    info = json.loads((held_out / "meta" / "info.json").read_text())
    print(f"planner: loading one frame in {args.planner_stride} of {held_out.name} ({info['total_frames']} frames)",
          flush=True)
    frames = load_frames(held_out, f"local/{held_out.name}", args.planner_stride, cfg["n_obs_steps"])
    idx = list(range(cfg["num_keypoints"]))  # stage1 is FORGE's System 2: all K points
    extra = {}
    if cfg["n_obs_steps"] > 1:  # the history's displacements: n_obs_steps - 1 of them
        extra["linear_history"] = linear_history_plans(args.dataset, frames, cfg["n_obs_steps"] - 1, idx)
    # the sampling steps enter the cache's name only when set, so the caches written before the option still match
    steps = "" if args.keypoint_steps is None else f"|steps{args.keypoint_steps}"
    sig = hashlib.sha1(f"{held_out}|{info['total_frames']}|{args.planner_stride}|{args.planner_samples}|"
                       f"{sorted(extra)}{steps}|image_ablations".encode()).hexdigest()[:10]
    cache = args.out / "planner" / f"stage1_{sig}.json"
    cache.parent.mkdir(parents=True, exist_ok=True)
    curve = planner_curve(run_dir, frames, cache, args.planner_samples, extra, args.keypoint_steps)
    curve = [c for c in curve if c["step"] <= args.stage1_steps]
    gap = training_gap(args, run_dir, frames["frames"], cfg["n_obs_steps"], idx, curve)
    from forge_datasets.dataset_format import dataset_identity

    # both builds by content hash: the same command builds other demonstrations on another CPU (docs/dataset.md)
    out = {"table": "planner", "preset": args.preset, "budget": budget(args), "run": "stage1",
           "dataset": dataset_identity(args.dataset, args.repo_id),
           "planner_dataset": {"repo_id": f"local/{held_out.name}", "episodes": frames["episodes"],
                               "sha256": dataset_identity(held_out, f"local/{held_out.name}")["sha256"],
                               "frames_measured": frames["frames"], "stride": args.planner_stride,
                               "samples": args.planner_samples,
                               "seed_offset": json.loads((held_out / "meta" / "forge_build.json").read_text()).get("seed_offset", 0)
                               if (held_out / "meta" / "forge_build.json").exists() else None},
           "curve": curve, "verdict": verdict(curve[-1]), "training_gap": gap}
    args.results_dir.mkdir(parents=True, exist_ok=True)
    path = args.results_dir / "benchmark_planner.json"
    path.write_text(json.dumps(out, indent=1))
    figure = args.figure.parent / "planner.png"
    planner_figure(out, figure)
    print(planner_markdown(out))
    print(f"wrote {path} and {figure}")
    return out


def training_gap(args, run_dir: Path, n_held_out: int, n_obs_steps: int, idx: list[int], curve: list[dict]) -> dict:
    """Every checkpoint also on episodes it trained on (the training build, about as many frames as the
    held-out ones), beside its held-out errors: a planner that keeps improving there while it stalls on
    new episodes memorises them; one no better there underfits. The linear fit is then in-sample too.
    Cached like the curve."""
    info = json.loads((args.dataset / "meta" / "info.json").read_text())
    stride = max(1, round(info["total_frames"] / max(n_held_out, 1)))
    print(f"planner: the checkpoints on one training frame in {stride}", flush=True)
    frames = load_frames(args.dataset, args.repo_id, stride, n_obs_steps)
    extra = {"linear_history": linear_history_plans(args.dataset, frames, n_obs_steps - 1, idx)} if n_obs_steps > 1 else {}
    steps = "" if args.keypoint_steps is None else f"|steps{args.keypoint_steps}"
    sig = hashlib.sha1(f"train|{args.dataset}|{info['total_frames']}|{stride}|{args.planner_samples}|"
                       f"{sorted(extra)}{steps}|image_ablations".encode()).hexdigest()[:10]
    train = {c["step"]: c for c in planner_curve(run_dir, frames, args.out / "planner" / f"stage1_{sig}.json",
                                                 args.planner_samples, extra, args.keypoint_steps)}
    rows = []
    for c in curve:
        t = train[c["step"]]
        rows.append({"step": c["step"], **{k: {g: {"train": t[k][g]["ade"], "held_out": c[k][g]["ade"]}
                                                for g in ("seen", "unseen") if g in t[k] and g in c[k]}
                                            for k in ("one_sample", "mean_of_n", "copy", "linear_history")
                                            if k in t and k in c}})
    return {"frames": frames["frames"], "episodes": frames["episodes"], "stride": stride, "curve": rows}


def gap_markdown(gap: dict) -> str:
    last = gap["curve"][-1]
    lines = [f"On episodes it trained on ({gap['frames']} frames of {gap['episodes']} training episodes, one in "
             f"{gap['stride']}) against the held-out ones, ADE px, training / held-out (the linear fit is in-sample "
             "on the training episodes too):\n",
             "| step | one sample, seen | one sample, unseen | mean of the samples, unseen | linear fit, unseen | copy, unseen |",
             "|---|---|---|---|---|---|"]
    for r in gap["curve"]:
        cell = lambda k, g, r=r: (f"{r[k][g]['train']:.2f} / {r[k][g]['held_out']:.2f}"  # noqa: E731
                                  if k in r and g in r[k] else "--")
        lines.append(f"| {r['step']} | {cell('one_sample', 'seen')} | {cell('one_sample', 'unseen')} | "
                     f"{cell('mean_of_n', 'unseen')} | {cell('linear_history', 'unseen')} | {cell('copy', 'unseen')} |")
    if "unseen" in last.get("one_sample", {}):
        u = last["one_sample"]["unseen"]
        lines.append(f"\nAt step {last['step']} one sample is {u['held_out'] / u['train']:.1f}x as far off on new "
                     "episodes of the unseen tools as on the ones it trained on.")
    return "\n".join(lines)


def planner_markdown(t: dict) -> str:
    """The last checkpoint's errors per tool, seen and unseen; then the learning curve (unseen tools)."""
    last = t["curve"][-1]
    groups = [g for g in last["copy"] if g not in ("all",)]
    head = ["plan (px)"] + [f"{g} ADE / FDE / hit" for g in groups]
    lines = [f"Stage-1 checkpoint at step {last['step']} ({last['keypoint_coords']} coordinates"
             + (f", sigma = {last['keypoint_motion_scale']:.4f}" if last.get("keypoint_motion_scale") else "") + "), "
             f"{t['planner_dataset']['frames_measured']} frames of {t['planner_dataset']['episodes']} held-out episodes "
             f"(`{t['planner_dataset']['repo_id']}`, one frame in {t['planner_dataset']['stride']}):\n",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for key, label in PLANS.items():
        if key not in last:
            continue
        cells = []
        for g in groups:
            e = last[key].get(g)
            cells.append("--" if e is None else f"{e['ade']:.2f} / {e['fde']:.2f} / {e['hit']:.2f}")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    v = t["verdict"]
    lines.append(f"\n**Does it plan?** {v['criterion']}: ADE ratio {v['ade_ratio']:.2f}, hitting-point ratio "
                 f"{v['hit_ratio']:.2f}: **{'yes' if v['plans'] else 'no'}**.\n")
    if "image_ratio" in v:
        lines.append(f"**Does it read the image?** {v['image_criterion']}: ratio {v['image_ratio']:.2f}: "
                     f"**{'yes' if v['reads_image'] else 'no'}**.\n")
    lines.append("Learning curve, unseen tools (ADE px, one sample / mean of the samples; copy and constant velocity beside):\n")
    lines.append("| step | one sample | mean of the samples | hit (one sample) | copy | constant velocity |")
    lines.append("|---|---|---|---|---|---|")
    for c in t["curve"]:
        u = {k: c[k]["unseen"] for k in PLANS if k in c}
        lines.append(f"| {c['step']} | {u['one_sample']['ade']:.2f} | {u["mean_of_n"]['ade']:.2f} | "
                     f"{u['one_sample']['hit']:.2f} | {u['copy']['ade']:.2f} | {u['constant_velocity']['ade']:.2f} |")
    if t.get("training_gap"):
        lines.append("\n" + gap_markdown(t["training_gap"]))
    return "\n".join(lines)


def planner_figure(t: dict, out: Path, w: int = 800, h: int = 360) -> Path:
    """ADE against training step, seen (dashed) and unseen tools; the no-skill plans as flat lines."""
    import cv2

    from .plots import FONT, LINE_COLOURS

    curve = t["curve"]
    steps = np.array([c["step"] for c in curve], dtype=float)
    series = []
    for i, key in enumerate(["one_sample", "mean_of_n", "copy", "constant_velocity"]):
        for group, dashed in (("unseen", False), ("seen", True)):
            ys = np.array([c[key][group]["ade"] for c in curve])
            series.append((f"{PLANS[key]}, {group}", ys, LINE_COLOURS[i % len(LINE_COLOURS)], dashed))
    img = np.full((h, w, 3), 255, np.uint8)
    left, right, top, bottom = 50, 290, 30, 40
    xmax = max(steps.max(), 1.0)
    ymax = max(s[1].max() for s in series) * 1.05
    x_of = lambda s: int(left + (w - left - right) * s / xmax)  # noqa: E731
    y_of = lambda v: int(h - bottom - (h - top - bottom) * v / ymax)  # noqa: E731
    for frac in np.linspace(0, 1, 5):
        v, s = ymax * frac, xmax * frac
        cv2.line(img, (left, y_of(v)), (w - right, y_of(v)), (230, 230, 230), 1)
        cv2.putText(img, f"{v:.1f}", (5, y_of(v) + 4), FONT, 0.4, (90, 90, 90), 1, cv2.LINE_AA)
        cv2.putText(img, f"{int(s)}", (x_of(s) - 12, h - bottom + 18), FONT, 0.4, (90, 90, 90), 1, cv2.LINE_AA)
    cv2.putText(img, "stage-1 step", (left + 150, h - 6), FONT, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, "keypoint plan error, held-out episodes (ADE, px)", (left, 20), FONT, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    for i, (label, ys, colour, dashed) in enumerate(series):
        pts = np.stack([[x_of(s) for s in steps], [y_of(v) for v in ys]], axis=1).astype(np.int32)
        if dashed:
            for a, b in zip(pts[:-1], pts[1:], strict=True):
                mid = ((a + b) // 2)
                cv2.line(img, tuple(int(x) for x in a), tuple(int(x) for x in mid), colour, 1, cv2.LINE_AA)
        else:
            cv2.polylines(img, [pts.reshape(-1, 1, 2)], False, colour, 2, cv2.LINE_AA)
        for p in pts:
            cv2.circle(img, tuple(int(x) for x in p), 2, colour, -1)
        cv2.putText(img, label, (w - right + 8, top + 14 + 17 * i), FONT, 0.36, colour, 1, cv2.LINE_AA)
    cv2.putText(img, "solid: unseen tools, dashed: seen", (w - right + 8, top + 14 + 17 * len(series) + 6), FONT, 0.36,
                (0, 0, 0), 1, cv2.LINE_AA)
    out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out), img)
    return out
