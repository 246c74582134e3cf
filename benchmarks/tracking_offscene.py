"""Tracking accuracy of forge-convert-real's keypoints on recordings that do not come from ToolHit's renderer.

    MUJOCO_GL=egl /tmp/rsvenv/bin/python benchmarks/record_robosuite.py --out /tmp/offscene   # robosuite's venv
    python benchmarks/tracking_offscene.py --recordings /tmp/offscene [--out benchmarks/results/tracking_offscene.json]

Each robosuite recording (benchmarks/record_robosuite.py: robomimic HDF5, images upside down as robosuite
stores them) is converted by `forge-convert-real`'s own tracking phase with its defaults
(`--flip-vertical auto`, the GrabCut mask from the two annotated clicks, farthest point sampling, the
default tracker), and every tracker option (and `local` without its re-detection) is run on the same frames,
points and mask. Errors in pixels
against the true motion of each first-frame pixel, over the frames where that point is truly visible, per
point type: the hitting point (on a finger tip), the 5 tool keypoints (those the converter put on the true
gripper; a point on the arm or the table is counted apart), the target (on the cube, static until struck).
"Moving" = hitting point + tool keypoints. Also the GrabCut mask's IoU against the true gripper.
An episode the converter would refuse (its default mask smaller than MIN_MASK_PIXELS) gets one more click
on the tool, as the converter's error message asks (the true gripper pixel nearest the gripper's centre),
for every mask; the JSON lists them (`tool_clicks_added`).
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

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from forge_datasets.convert_real import DEFAULT_MASK, MIN_MASK_PIXELS, RealConverter  # noqa: E402
from forge_datasets.dataset_format import content_sha256  # noqa: E402
from forge_datasets.export_sim import rigid_point_tracks  # noqa: E402
from forge_datasets.real_io import open_input, resolve_flip  # noqa: E402
from forge_datasets.tracking import (  # noqa: E402
    DEFAULT_TRACKER,
    TRACKERS,
    LocalRigidTracker,
    make_mask,
    make_tracker,
    tool_keypoints,
)


class Truth:
    """Ground truth of one recorded demo: the true track of any first-frame pixel (record_robosuite.py)."""

    def __init__(self, z, demo: str):
        self.depth = z[f"{demo}/depth"].astype(np.float32)
        self.body0 = z[f"{demo}/body"].astype(int)
        self.xpos, self.xmat = z[f"{demo}/xpos"], z[f"{demo}/xmat"]
        self.hit, self.target = z[f"{demo}/hit"], z[f"{demo}/target"]
        self.cam_pos, self.cam_mat, self.f = z["cam_pos"], z["cam_mat"], float(z["focal_px"])
        self.tool_bodies = z["tool_bodies"]
        self.T, self.h, self.w = self.depth.shape

    @property
    def tool_mask(self) -> np.ndarray:
        return np.isin(self.body0, self.tool_bodies)

    def tracks(self, px: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """first-frame pixels (N, 2) -> true tracks (T, N, 2), truly visible (T, N) bool, body (N,)"""
        body = self.body0[np.clip(np.floor(px[:, 1]).astype(int), 0, self.h - 1), np.clip(np.floor(px[:, 0]).astype(int), 0, self.w - 1)]
        camera = {"focal_px": self.f, "pos": self.cam_pos, "mat": self.cam_mat}
        tracks, visible = rigid_point_tracks(px, self.depth, camera, self.xpos, self.xmat, body)
        return tracks, visible, body


def naive_lk(frames: np.ndarray, points: np.ndarray) -> np.ndarray:
    """The baseline: plain frame-to-frame OpenCV pyramidal Lucas-Kanade (OpenCV's defaults but a 15 px window,
    the converter's at 128 px), no checks, a lost point stays where it was."""
    grays = [cv2.cvtColor(np.ascontiguousarray(f), cv2.COLOR_RGB2GRAY) for f in frames]
    p = points.reshape(-1, 1, 2).astype(np.float32) - 0.5
    out = [p.reshape(-1, 2) + 0.5]
    for a, b in zip(grays[:-1], grays[1:], strict=False):
        q, st, _ = cv2.calcOpticalFlowPyrLK(a, b, p, None, winSize=(15, 15), maxLevel=3)
        p = np.where(st.reshape(-1, 1, 1) == 1, q, p)
        out.append(p.reshape(-1, 2) + 0.5)
    return np.stack(out)


def stats(errs) -> dict:
    e = np.concatenate(errs) if isinstance(errs, list) else errs
    return {"mean_px": float(e.mean()), "p95_px": float(np.percentile(e, 95)), "n": int(e.size)} if e.size else {"n": 0}


def errors(tracks: np.ndarray, truth: Truth, points: np.ndarray) -> dict[str, np.ndarray]:
    gt, vis, body = truth.tracks(points)
    err = np.linalg.norm(tracks - gt, axis=-1)
    on_tool = np.isin(body, truth.tool_bodies)
    out = {"hitting point": err[:, 0][vis[:, 0]], "target": err[:, 1][vis[:, 1]]}
    tool = np.zeros_like(vis)
    tool[:, 2:] = vis[:, 2:] & on_tool[None, 2:]
    off = np.zeros_like(vis)
    off[:, 2:] = vis[:, 2:] & ~on_tool[None, 2:]
    out["tool keypoints"], out["tool keypoints off the gripper"] = err[tool], err[off]
    out["moving"] = np.concatenate([out["hitting point"], out["tool keypoints"]])
    return out


NO_REDETECT = "local, no re-detection"  # the ablation: LocalRigidTracker(reacquire=False, redetect=False)
MASKS = ("auto", "grabcut", "motion", "true")  # the default, --mask grabcut, --mask motion, the true gripper mask (an oracle)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--recordings", type=Path, required=True, help="record_robosuite.py --out")
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/tracking_offscene.json"))
    a = p.parse_args()
    if not sorted(a.recordings.glob("robosuite_*.hdf5")):
        raise SystemExit(f"--recordings {a.recordings}: no robosuite_<camera>.hdf5 there; record them first with "
                         f"benchmarks/record_robosuite.py --out {a.recordings} (in robosuite's own venv)")
    methods = ["naive LK", *TRACKERS, NO_REDETECT]
    acc = {(mk, m): {} for mk in MASKS for m in methods}
    seconds = dict.fromkeys(methods, 0.0)
    rows, ious, frames_total, pipeline_s = [], {mk: [] for mk in MASKS}, 0, 0.0
    for h5 in sorted(a.recordings.glob("robosuite_*.hdf5")):
        cam = h5.stem.removeprefix("robosuite_")
        z = np.load(h5.with_suffix(".truth.npz"))
        flip = resolve_flip("auto", "hdf5", h5)
        _, listing = open_input("hdf5", h5, cam, None, flip_vertical=flip)
        truths = {name: Truth(z, name) for name, _ in listing}
        # where the converter would refuse an episode (its default mask too small), one more click on the tool,
        # as its error message asks: the true gripper pixel nearest the gripper's centre; every mask gets it
        clicks = {}
        for name, load in listing:
            t = truths[name]
            if make_mask(DEFAULT_MASK, load().frames, t.hit, t.target)[0].sum() < MIN_MASK_PIXELS:
                ys, xs = np.nonzero(t.tool_mask)
                i = np.argmin((xs - xs.mean()) ** 2 + (ys - ys.mean()) ** 2)
                clicks[name] = np.array([[xs[i] + 0.5, ys[i] + 0.5]])
        with tempfile.TemporaryDirectory() as tmp:
            ann = Path(tmp) / "ann.json"
            ann.write_text(json.dumps({"episodes": {n: {"hit_point": t.hit.tolist(), "target_point": t.target.tolist(),
                                                        "tool": "gripper", **({"tool_points": clicks[n].tolist()} if n in clicks else {})}
                                                    for n, t in truths.items()}}))
            # the converter's own tracking phase, defaults but for the camera (auto flip: upright frames)
            conv = RealConverter(h5, "hdf5", ann, Path(tmp) / "out", "local/offscene", camera=cam, flip_vertical=flip)
            t0 = time.perf_counter()
            conv.track(listing)
            pipeline_s += time.perf_counter() - t0
            for name, load in listing:
                ep, truth = load(), truths[name]
                with np.load(conv._cache(name)) as c:
                    kps = c["keypoints"]
                    conv_mask = np.unpackbits(c["mask"])[: int(np.prod(c["mask_shape"]))].reshape(c["mask_shape"]).astype(bool)
                made = {mk: make_mask(mk, ep.frames, truth.hit, truth.target, clicks.get(name)) for mk in MASKS if mk != "true"}
                which = made["auto"][1]
                masks = {**{mk: m for mk, (m, _) in made.items()}, "true": truth.tool_mask}
                assert np.array_equal(conv_mask, masks[DEFAULT_MASK]), "the converter's mask is not its default's"
                frames_total += len(ep.frames)
                row = {"recording": f"{cam}/{name}", "frames": len(ep.frames), "auto_mask": which, "tool_click": name in clicks}
                for mk, mask in masks.items():
                    iou = float((mask & truth.tool_mask).sum() / max((mask | truth.tool_mask).sum(), 1))
                    ious[mk].append(iou)
                    row[f"mask_iou_{mk}"] = round(iou, 3)
                    points = np.vstack([truth.hit, truth.target, tool_keypoints(mask, truth.hit)]).astype(np.float32)
                    for m in methods:
                        t0 = time.perf_counter()
                        tracks = (naive_lk(ep.frames, points) if m == "naive LK" else
                                  LocalRigidTracker(reacquire=False, redetect=False).track(ep.frames, points, mask)[0] if m == NO_REDETECT
                                  else make_tracker(m).track(ep.frames, points, mask)[0])
                        seconds[m] += time.perf_counter() - t0
                        if mk == DEFAULT_MASK and m == DEFAULT_TRACKER:
                            assert np.allclose(tracks, kps, atol=1e-3), "the converter's tracks differ from the default tracker's"
                        e = errors(tracks, truth, points)
                        for k, v in e.items():
                            acc[(mk, m)].setdefault(k, []).append(v)
                        row[f"{mk}/{m}"] = {k: round(float(v.mean()), 2) if v.size else None for k, v in e.items()}
                rows.append(row)
                print(f"{cam}/{name}: T={len(ep.frames)} mask IoU " + " ".join(f"{mk} {row[f'mask_iou_{mk}']:.2f}" for mk in MASKS)
                      + "; moving mean px: " + ", ".join(f"{m} {row[f'grabcut/{m}']['moving']}" for m in methods), flush=True)
    n_masks = len(MASKS)
    files = [f for h5 in sorted(a.recordings.glob("robosuite_*.hdf5")) for f in (h5, h5.with_suffix(".truth.npz"))]
    # the recordings by folder name, files and content hash: no local path in the results
    recordings = {"folder": a.recordings.name, "files": [f.name for f in files], "episodes": len(rows),
                  "sha256": content_sha256(a.recordings, files)}
    result = {"recordings": recordings, "episodes": len(rows), "frames": frames_total,
              "tool_clicks_added": [r["recording"] for r in rows if r["tool_click"]],
              "machine": platform.processor() or platform.machine(), "cpus": os.cpu_count(), "default_tracker": DEFAULT_TRACKER,
              "mask_iou_mean": {mk: float(np.mean(v)) for mk, v in ious.items()},
              "converter_tracking_ms_per_frame": 1000 * pipeline_s / frames_total,
              "results": {mk: {m: {k: stats(v) for k, v in acc[(mk, m)].items()} for m in methods} for mk in MASKS},
              "ms_per_frame": {m: 1000 * seconds[m] / (n_masks * frames_total) for m in methods},
              "per_episode": rows}
    print(f"\n{len(rows)} episodes, {frames_total} frames; refused without one more click on the tool (given): "
          f"{', '.join(result['tool_clicks_added']) or 'none'}; mask IoU against the true gripper: "
          + ", ".join(f"{mk} {v:.2f}" for mk, v in result["mask_iou_mean"].items()))
    kinds = ["moving", "hitting point", "tool keypoints", "target"]
    print(f"{'mask / tracker':34s}" + "".join(f"{k:>22s}" for k in kinds) + "   ms/frame")
    for mk in MASKS:
        for m in methods:
            r = result["results"][mk][m]
            print(f"{mk + ' / ' + m:34s}" + "".join(f"{r[k]['mean_px']:9.2f} (p95 {r[k]['p95_px']:5.1f})" if r[k]["n"] else f"{'-':>22s}"
                                                  for k in kinds) + f"   {result['ms_per_frame'][m]:.1f}")
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(result, indent=1))
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
