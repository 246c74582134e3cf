"""`--tracker lk`: pyramidal Lucas-Kanade with a forward-backward check, made aware that the tool is
rigid, offline (`LKTracker.track`) and one frame at a time (`OnlineLK`); the LK helpers the other
trackers and the motion mask share."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .base import TARGET, TOOL_GROUP
from .target import TargetMatcher


def lk_forward_backward(a: np.ndarray, b: np.ndarray, p0: np.ndarray, fb_max: float, lk: dict,
                         guess: np.ndarray | None = None):
    """Pyramidal LK from grey image a to b and back: p0 (N, 2) in OpenCV's pixel coordinates (centres at
    integers) -> (positions in b (N, 2), ok (N,): both passes found the point and the round trip missed
    by <= fb_max px). `guess` (N, 2): where to start in b (LK's initial flow; the way back then starts at
    p0), for a point looked for far from where it was in a."""
    p0 = p0.reshape(-1, 1, 2).astype(np.float32)
    if guess is None:
        p1, st1, _ = cv2.calcOpticalFlowPyrLK(a, b, p0, None, **lk)
        p0r, st2, _ = cv2.calcOpticalFlowPyrLK(b, a, p1, None, **lk)
    else:
        start, flags = guess.reshape(-1, 1, 2).astype(np.float32).copy(), cv2.OPTFLOW_USE_INITIAL_FLOW
        p1, st1, _ = cv2.calcOpticalFlowPyrLK(a, b, p0, start, flags=flags, **lk)
        p0r, st2, _ = cv2.calcOpticalFlowPyrLK(b, a, p1, p0.copy(), flags=flags, **lk)
    fb = np.linalg.norm((p0r - p0).reshape(-1, 2), axis=1)
    return p1.reshape(-1, 2), (st1.ravel() == 1) & (st2.ravel() == 1) & (fb <= fb_max)


@dataclass
class LKConfig:
    window_frac: float = 0.12  # LK window, fraction of the image's short side (odd, 9..31 px)
    levels: int = 3  # pyramid levels
    fb_frac: float = 0.01  # forward-backward error allowed, fraction of the short side (>= 0.5 px)
    # corners on the tool that help carry its rigid motion (0: the motion from the 6 tool keypoints
    # alone); None: 40 on images up to 160 px, 0 above, from benchmarks/tracking_accuracy.py, where the
    # corners lower the mean error 13 % at 128 px and raise it 8 % at 256 px (docs/real_data.md)
    support_points: int | None = None
    support_quality: float = 0.01  # cv2.goodFeaturesToTrack quality level


class LKTracker:
    """Pyramidal Lucas-Kanade with a forward-backward check, made aware that the tool is rigid.

    Every frame, the hitting point and the 5 tool keypoints (and, on small images, more corners on
    the tool) are tracked forward and back; a point whose round trip misses by more than the
    threshold is not trusted. The tool's motion is a similarity transform fitted (RANSAC) to its
    trusted points; a keypoint that was not trusted, or that strays from that motion (it slipped
    onto the background at the tool's edge), is moved with the tool instead and flagged not
    visible. Tracking of it resumes as soon as its own round trip passes again. The target point:
    `TargetMatcher`."""

    def __init__(self, cfg: LKConfig | None = None):
        self.cfg = cfg or LKConfig()

    def _params(self, shape) -> dict:
        size = min(shape[:2])
        win = int(np.clip(round(self.cfg.window_frac * size) // 2 * 2 + 1, 9, 31))
        return {"winSize": (win, win), "maxLevel": self.cfg.levels,
                    "criteria": (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.01)}

    def _flow(self, a: np.ndarray, b: np.ndarray, pts: np.ndarray, fb_max: float, lk: dict):
        """pts (N, 2) in a -> (positions in b, trusted mask)"""
        p1, ok = lk_forward_backward(a, b, pts.astype(np.float32) - 0.5, fb_max, lk)  # OpenCV: centres at integers
        return p1 + 0.5, ok

    def _support(self, gray: np.ndarray, region: np.ndarray, n: int) -> np.ndarray:
        if n <= 0:  # no support corners: the tool's motion from its keypoints alone
            return np.zeros((0, 2), np.float32)
        c = cv2.goodFeaturesToTrack(gray, n, self.cfg.support_quality, 2, mask=region.astype(np.uint8))
        return np.zeros((0, 2), np.float32) if c is None else c.reshape(-1, 2) + 0.5

    def online(self, frame0: np.ndarray, points: np.ndarray, tool_mask: np.ndarray,
               target_image: np.ndarray | None = None) -> OnlineLK:
        return OnlineLK(self, frame0, points, tool_mask, target_image)

    def track(self, frames: np.ndarray, points: np.ndarray, tool_mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """frames (T, H, W, 3) uint8, points (7, 2) on frame 0 ([hitting, target, 5 tool]), tool_mask
        (H, W) of frame 0 -> tracks (T, 7, 2) pixels and visible (T, 7) in {0, 1}. Offline: the target's
        template comes from the episode's per-pixel median image; otherwise `OnlineLK`, frame by frame."""
        return track_offline(self, frames, points, tool_mask)

    @staticmethod
    def _rigid_motion(src: np.ndarray, dst: np.ndarray, tol: float):
        """A function moving points like the object: a similarity transform with RANSAC from >= 3
        matches, the median shift from fewer, no motion from none."""
        if len(src) >= 3:
            m, _ = cv2.estimateAffinePartial2D(src, dst, method=cv2.RANSAC, ransacReprojThreshold=tol)
            if m is not None:
                return lambda p: p @ m[:, :2].T + m[:, 2]
        if len(src):
            shift = np.median(dst - src, axis=0)
            return lambda p: p + shift
        return lambda p: p


class OnlineLK:
    """LKTracker one frame at a time: what a robot's camera stream needs (FORGE's observation.keypoints at
    every step, from a first-frame annotation). `LKTracker.track` is this loop over a recording, so the
    two agree exactly when given the same target reference image (tests/datasets_builders).

    frame0 (H, W, 3) uint8 and points (7, 2) on it ([hitting, target, 5 tool]), tool_mask (H, W) of frame 0;
    target_image: the grey image the target's template is cut from (default: frame 0; offline, the
    recording's median image)."""

    def __init__(self, tracker: LKTracker, frame0: np.ndarray, points: np.ndarray, tool_mask: np.ndarray,
                 target_image: np.ndarray | None = None):
        self.tracker, self.cfg = tracker, tracker.cfg
        h, w = frame0.shape[:2]
        self.h, self.w = h, w
        self.lk = tracker._params(frame0.shape)
        size = min(h, w)
        self.fb_max = max(0.5, self.cfg.fb_frac * size)
        self.gray = cv2.cvtColor(np.ascontiguousarray(frame0), cv2.COLOR_RGB2GRAY)
        self.idx = list(TOOL_GROUP)
        region = cv2.dilate(tool_mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        self.n_support = self.cfg.support_points if self.cfg.support_points is not None else (40 if size <= 160 else 0)
        self.support = tracker._support(self.gray, region, self.n_support)
        self.target = TargetMatcher(self.gray if target_image is None else target_image, points[TARGET], size)
        self.points = np.asarray(points, np.float32).copy()
        self.visible = self._inside(self.points).astype(np.float32)

    def _inside(self, p: np.ndarray) -> np.ndarray:
        return (p[:, 0] >= 0) & (p[:, 0] < self.w) & (p[:, 1] >= 0) & (p[:, 1] < self.h)

    def step(self, frame: np.ndarray, gray: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The next frame (H, W, 3) uint8 -> keypoints (7, 2) pixels and visible (7,) in {0, 1}."""
        tr, idx, fb_max, lk = self.tracker, self.idx, self.fb_max, self.lk
        a = self.gray
        b = gray if gray is not None else cv2.cvtColor(np.ascontiguousarray(frame), cv2.COLOR_RGB2GRAY)
        prev = self.points
        pts, vis = prev.copy(), self.visible.copy()
        prev_k = prev[idx]
        new_k, ok_k = tr._flow(a, b, prev_k, fb_max, lk)
        support = self.support
        new_s, ok_s = tr._flow(a, b, support, fb_max, lk) if len(support) else (support, np.zeros(0, bool))
        src = np.vstack([prev_k[ok_k], support[ok_s]])
        dst = np.vstack([new_k[ok_k], new_s[ok_s]])
        moved = tr._rigid_motion(src, dst, fb_max)(prev_k)
        # a trusted keypoint that disagrees with the tool's motion slid off it
        agree = np.linalg.norm(new_k - moved, axis=1) <= 3 * fb_max
        trusted = ok_k & (agree if len(src) >= 3 else True)
        pts[idx] = np.where(trusted[:, None], new_k, moved)
        vis[idx] = trusted & self._inside(pts[idx])
        support = new_s[ok_s]
        if self.n_support > 0 and len(support) < self.n_support // 3:  # re-seed inside the keypoints' hull
            hull = np.zeros((self.h, self.w), np.uint8)
            cv2.fillConvexPoly(hull, cv2.convexHull(pts[idx].astype(np.int32)), 1)
            support = np.vstack([support, tr._support(b, hull.astype(bool), self.n_support)])
        self.support = support
        pts[TARGET], vis[TARGET] = self.target(b, prev[TARGET])
        self.points, self.visible, self.gray = pts.astype(np.float32), vis.astype(np.float32), b
        return self.points.copy(), self.visible.copy()


def track_offline(tracker, frames: np.ndarray, points: np.ndarray, tool_mask: np.ndarray):
    """frames (T, H, W, 3) uint8, points (7, 2) on frame 0 ([hitting, target, 5 tool]), tool_mask (H, W) of
    frame 0 -> tracks (T, 7, 2) pixels and visible (T, 7) in {0, 1}: the tracker's online loop over the
    recording, the target's template cut from the recording's per-pixel median image."""
    grays = [cv2.cvtColor(np.ascontiguousarray(f), cv2.COLOR_RGB2GRAY) for f in frames]
    online = tracker.online(frames[0], points, tool_mask, np.median(np.stack(grays), axis=0).astype(np.uint8))
    tracks = np.zeros((len(frames), len(points), 2), np.float32)
    visible = np.zeros((len(frames), len(points)), np.float32)
    tracks[0], visible[0] = online.points, online.visible
    for t in range(1, len(frames)):
        tracks[t], visible[t] = online.step(frames[t], gray=grays[t])
    return tracks, visible



def grid_tracks(grays: list, step: int, fb_max: float, lk: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A grid of points on frame 0 every `step` px, tracked frame to frame (LK, forward-backward checked)
    -> grid (N, 2), positions (T, N, 2), alive (T, N): a point stays alive until its first failed check."""
    h, w = grays[0].shape
    ys, xs = np.mgrid[step // 2 : h : step, step // 2 : w : step]
    grid = np.stack([xs.ravel() + 0.5, ys.ravel() + 0.5], axis=1).astype(np.float32)
    pos = np.zeros((len(grays), len(grid), 2), np.float32)
    alive = np.zeros((len(grays), len(grid)), bool)
    pos[0], alive[0] = grid, True
    for t in range(1, len(grays)):
        idx = np.nonzero(alive[t - 1])[0]
        pos[t] = pos[t - 1]
        if not len(idx):
            break
        p1, ok = lk_forward_backward(grays[t - 1], grays[t], pos[t - 1, idx] - 0.5, fb_max, lk)
        ok &= (p1[:, 0] >= 0) & (p1[:, 0] < w - 1) & (p1[:, 1] >= 0) & (p1[:, 1] < h - 1)
        pos[t, idx[ok]] = p1[ok] + 0.5
        alive[t, idx[ok]] = True
    return grid, pos, alive
