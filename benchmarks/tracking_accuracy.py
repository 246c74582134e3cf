"""Accuracy of forge-convert-real's offline keypoints on rendered ToolHit video, against the simulator.

    python benchmarks/tracking_accuracy.py [--episodes 1] [--image-size 128] [--mask M] [--tracker T] [--out ...json]

For every tool x setting, scripted ToolHit episodes are written as a folder of MP4 (H.264, crf 18) +
npz episodes with first-frame annotations taken from the simulator (whole pixels, as a person
clicks), converted by forge-convert-real with its defaults (or --mask / --tracker), and compared with the ground truth (forge_datasets.export_sim.tracking_errors):
- pipeline: the converted dataset's 7 keypoints, each against the true motion of its own point;
- tracker: the pipeline's tracker alone, started from the env's exact keypoints (with the same mask),
  against the env's keypoints; likewise every offline tracker (`tracker_<name>_alone`); and, as an
  ablation of `lk`, with 0 and with 40 corners on the tool carrying its motion (it picks 40 up to
  160 px, 0 above);
- mask IoU of the tool mask against the segmentation render, and how many of the 5 tool
  keypoints landed on the true tool (the others, e.g. on a finger, are left out of the pipeline errors).
Errors in pixels of the --image-size image, over frames where the point is truly visible. Run twice:
annotations with the hitting and target point only, and with one more click on the tool.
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

import numpy as np  # noqa: E402

from forge_datasets.convert_real import DEFAULT_MASK, RealConverter  # noqa: E402
from forge_datasets.export_sim import export, record_episodes, tracking_errors  # noqa: E402
from forge_datasets.real_io import open_input  # noqa: E402
from forge_datasets.tracking import DEFAULT_TRACKER, TRACKERS, LKConfig, LKTracker, make_tracker  # noqa: E402
from gym_toolhit import SETTINGS, TOOLS  # noqa: E402


def stats(errs: np.ndarray) -> dict:
    return {"mean_px": float(errs.mean()), "p95_px": float(np.percentile(errs, 95)), "n": int(errs.size)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=1, help="per tool and setting")
    p.add_argument("--image-size", type=int, default=128)
    p.add_argument("--out", type=Path, help="default benchmarks/results/tracking_accuracy[_<size>px].json")
    p.add_argument("--mask", default=DEFAULT_MASK, help="the pipeline's forge-convert-real --mask")
    p.add_argument("--tracker", default=DEFAULT_TRACKER, help="the pipeline's forge-convert-real --tracker")
    args = p.parse_args()
    suffix = "" if args.image_size == 128 else f"_{args.image_size}px"
    args.out = args.out or Path(f"benchmarks/results/tracking_accuracy{suffix}.json")

    eps = record_episodes(TOOLS, SETTINGS, args.episodes, args.image_size)
    result = {"image_size": args.image_size, "mask": args.mask, "tracker": args.tracker, "episodes": len(eps), "frames": int(sum(len(e.actions) for e in eps)),
              "machine": platform.processor() or platform.machine(), "cpus": os.cpu_count()}
    for clicks in (0, 1):
        print(f"\nannotations: hitting point, target point and {clicks} click(s) on the tool")
        result[f"tool_clicks_{clicks}"] = run(eps, clicks, args.mask, args.tracker)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1))
    print(f"wrote {args.out}")


def run(eps, clicks: int, mask_kind: str, tracker: str) -> dict:
    rows, pipe_all, trk_all, agree = [], [], [], []
    alone = {name: [] for name in TRACKERS}
    support = {0: [], 40: []}
    with tempfile.TemporaryDirectory() as tmp:
        inp = Path(tmp) / "episodes"
        ann = export("folder", inp, eps, tool_clicks=clicks)
        conv = RealConverter(inp, "folder", ann, Path(tmp) / "out", "local/tracking_accuracy", mask=mask_kind, tracker=tracker)
        _, listing = open_input("folder", inp, "agentview", None)
        t0 = time.perf_counter()
        conv.track(listing)
        seconds = time.perf_counter() - t0
        decoded = {name: load().frames for name, load in listing}
        for e in eps:
            with np.load(conv._cache(e.name)) as z:
                kps = z["keypoints"]
                mask = np.unpackbits(z["mask"])[: int(np.prod(z["mask_shape"]))].reshape(z["mask_shape"]).astype(bool)
            pipe, on_tool = tracking_errors(e, kps)
            frames = decoded[e.name]
            tr, vis = make_tracker(tracker).track(frames, e.keypoints[0], mask)
            for name in TRACKERS:
                tr_a, _ = make_tracker(name).track(frames, e.keypoints[0], mask)
                alone[name].append(np.linalg.norm(tr_a - e.keypoints, axis=-1)[e.visible > 0])
            trk = np.linalg.norm(tr - e.keypoints, axis=-1)[e.visible > 0]
            agree.append(((vis > 0) == (e.visible > 0)).ravel())
            for n in (0, 40):
                tr_n, _ = LKTracker(LKConfig(support_points=n)).track(frames, e.keypoints[0], mask)
                support[n].append(np.linalg.norm(tr_n - e.keypoints, axis=-1)[e.visible > 0])
            iou = float((mask & e.tool_mask).sum() / max((mask | e.tool_mask).sum(), 1))
            rows.append({"episode": e.name, "frames": len(frames), "mask_iou": iou,
                         "tool_keypoints_on_tool": int(on_tool.sum()), "pipeline": stats(pipe), "tracker": stats(trk)})
            pipe_all.append(pipe)
            trk_all.append(trk)
            print(f"{e.name:16s} T={len(frames):3d} mask IoU {iou:.2f} on tool {on_tool.sum()}/5  pipeline mean "
                  f"{pipe.mean():5.2f} p95 {np.percentile(pipe, 95):5.2f} px  tracker mean {trk.mean():5.2f} "
                  f"p95 {np.percentile(trk, 95):5.2f} px")
    frames_total = sum(r["frames"] for r in rows)
    out = {
        "pipeline": stats(np.concatenate(pipe_all)), "tracker": stats(np.concatenate(trk_all)),
        **{f"tracker_with_{n}_support_corners": stats(np.concatenate(v)) for n, v in support.items()},
        **{f"tracker_{name}_alone": stats(np.concatenate(v)) for name, v in alone.items()},
        # the tracker's visible flag (its own checks passed) against the simulator's ray-cast visibility
        "visibility_agreement": float(np.concatenate(agree).mean()),
        "mask_iou_mean": float(np.mean([r["mask_iou"] for r in rows])),
        "tool_keypoints_on_tool": sum(r["tool_keypoints_on_tool"] for r in rows), "tool_keypoints": 5 * len(rows),
        "keypoint_seconds_per_frame": seconds / frames_total, "per_episode": rows,
    }
    print(f"ALL {len(rows)} episodes, {frames_total} frames: pipeline mean {out['pipeline']['mean_px']:.2f} p95 "
          f"{out['pipeline']['p95_px']:.2f} px; tracker alone mean {out['tracker']['mean_px']:.2f} p95 "
          f"{out['tracker']['p95_px']:.2f} px (0 / 40 support corners: mean "
          f"{out['tracker_with_0_support_corners']['mean_px']:.2f} / {out['tracker_with_40_support_corners']['mean_px']:.2f}, p95 "
          f"{out['tracker_with_0_support_corners']['p95_px']:.2f} / {out['tracker_with_40_support_corners']['p95_px']:.2f}); visibility flags agree with the simulator's on "
          f"{out['visibility_agreement']:.0%} of point-frames; mask IoU {out['mask_iou_mean']:.2f}; tool keypoints on the true tool "
          f"{out['tool_keypoints_on_tool']}/{out['tool_keypoints']}; "
          f"{1000 * out['keypoint_seconds_per_frame']:.1f} ms per frame (decode + mask + track); each tracker alone: "
          + ", ".join(f"{name} mean {out[f'tracker_{name}_alone']['mean_px']:.2f} p95 {out[f'tracker_{name}_alone']['p95_px']:.2f}"
                      for name in TRACKERS))
    return out


if __name__ == "__main__":
    main()
