"""FORGE's keypoints from a video alone (paper Appx. A.1): tool mask -> 5 tool keypoints by farthest
point sampling seeded at the hitting point -> all 7 points tracked through the episode.

Offline defaults, no weights: the tool mask by OpenCV GrabCut seeded at the annotated hitting point
(or a mask the user supplies), tracking by pyramidal Lucas-Kanade with a forward-backward check.
The paper's models are optional: SAM2 for the mask (`pip install .[sam2]`, a local checkpoint) and
CoTracker for tracking (a local torch-hub copy; its licence is CC BY-NC 4.0, non-commercial).

Pixels everywhere: `(x, y)`, x right, y down, the centre of the top-left pixel at (0.5, 0.5), as
ToolHit's `observation.keypoints`.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from gym_toolhit.camera import farthest_point_sampling
from gym_toolhit.toolhit import N_TOOL_KEYPOINTS

TOOL_GROUP = (0, 2, 3, 4, 5, 6)  # hitting point + 5 tool keypoints: all on the rigid tool
TARGET = 1


class ModelLoadError(RuntimeError):
    """An optional model (SAM2, CoTracker) is missing or could not be loaded; the message says why."""


def _to_index(px: np.ndarray) -> tuple[int, int]:
    """pixel position (x, y) -> (row, col) of the pixel containing it"""
    return int(np.clip(np.floor(px[1]), 0, 1e9)), int(np.clip(np.floor(px[0]), 0, 1e9))


def _disk(shape, centre: np.ndarray, radius: float) -> np.ndarray:
    ys, xs = np.mgrid[: shape[0], : shape[1]]
    return (xs + 0.5 - centre[0]) ** 2 + (ys + 0.5 - centre[1]) ** 2 <= radius**2


# ---------------------------------------------------------------------------------------- masks
def grabcut_mask(image: np.ndarray, hit_px: np.ndarray, target_px: np.ndarray, iters: int = 5,
                 extra_foreground: np.ndarray | None = None) -> np.ndarray:
    """Tool mask (H, W) bool by GrabCut from two clicks: the hitting point is on the tool (sure
    foreground), the target point and the image border are not (sure background); the tool is
    assumed to lie within 30 % of the image size around the hitting point (probable foreground).
    `extra_foreground` (N, 2): more clicks on the tool, for a tool whose colour is close to the
    scene's. The connected component containing the hitting point is returned. If that is a speck
    (a thin tool part, 1-2 px wide in a small image, erased by GrabCut's smoothness term), the
    segmentation is redone on the image enlarged to >= 384 px and scaled back."""
    h, w = image.shape[:2]
    mask = _grabcut(image, hit_px, target_px, iters, extra_foreground, 1)
    up = int(np.ceil(384 / min(h, w)))
    if mask.sum() < max(20, 0.002 * h * w) and up > 1:
        mask = _grabcut(image, hit_px, target_px, iters, extra_foreground, up)
    return mask


def _grabcut(image, hit_px, target_px, iters, extra_foreground, up: int) -> np.ndarray:
    h0, w0 = image.shape[:2]
    if up > 1:
        image = cv2.resize(image, (w0 * up, h0 * up), interpolation=cv2.INTER_CUBIC)
    hit_px, target_px = np.asarray(hit_px) * up, np.asarray(target_px) * up
    h, w = image.shape[:2]
    size = min(h, w)
    m = np.full((h, w), cv2.GC_PR_BGD, np.uint8)
    m[_disk((h, w), hit_px, 0.3 * size)] = cv2.GC_PR_FGD
    m[_disk((h, w), target_px, 0.04 * size)] = cv2.GC_BGD
    border = max(1, size // 64)
    m[:border], m[-border:], m[:, :border], m[:, -border:] = cv2.GC_BGD, cv2.GC_BGD, cv2.GC_BGD, cv2.GC_BGD
    for p in [hit_px, *([] if extra_foreground is None else np.asarray(extra_foreground) * up)]:
        m[_disk((h, w), p, max(1.5, 0.015 * size))] = cv2.GC_FGD
    bgd, fgd = np.zeros((1, 65)), np.zeros((1, 65))
    cv2.setRNGSeed(0)  # GrabCut's colour models start from k-means on OpenCV's global RNG: same input, same mask
    cv2.grabCut(np.ascontiguousarray(image[..., ::-1]), m, None, bgd, fgd, iters, cv2.GC_INIT_WITH_MASK)
    fg = ((m == cv2.GC_FGD) | (m == cv2.GC_PR_FGD)).astype(np.uint8)
    _, labels = cv2.connectedComponents(fg, connectivity=8)
    comp = labels == labels[_to_index(hit_px)]
    return comp.reshape(h0, up, w0, up).mean(axis=(1, 3)) >= 0.5 if up > 1 else comp


class Sam2Masker:
    """SAM2's image predictor prompted with the hitting point (positive) and the target point
    (negative), as the paper (Appx. A.1). Weights from a local checkpoint: nothing is downloaded."""

    def __init__(self, checkpoint: str, config: str, device: str = "cpu"):
        try:
            from sam2.build_sam import build_sam2
            from sam2.sam2_image_predictor import SAM2ImagePredictor
        except ImportError as e:
            raise ModelLoadError("--mask sam2 needs SAM2: pip install 'lerobot_policy_forge[sam2]'") from e
        try:
            self.predictor = SAM2ImagePredictor(build_sam2(config, checkpoint, device=device))
        except Exception as e:  # noqa: BLE001 - hydra, torch.load and state-dict errors all mean "fix the paths"
            raise ModelLoadError(f"--mask sam2: could not load SAM2 from --sam2-config {config} and "
                                 f"--sam2-checkpoint {checkpoint} ({type(e).__name__}: {str(e).splitlines()[0]})") from None

    def __call__(self, image: np.ndarray, hit_px: np.ndarray, target_px: np.ndarray) -> np.ndarray:
        self.predictor.set_image(image)
        masks, scores, _ = self.predictor.predict(point_coords=np.array([hit_px, target_px]),
                                                  point_labels=np.array([1, 0]), multimask_output=True)
        return masks[int(np.argmax(scores))].astype(bool)


def tool_keypoints(mask: np.ndarray, hit_px: np.ndarray, n: int = N_TOOL_KEYPOINTS) -> np.ndarray:
    """(n, 2) pixels: farthest point sampling on the mask seeded at the hitting point (the sim
    builder's rule). The mask is eroded by ~1 % of the image size first, so the points lie inside
    the tool, where a tracker sees the tool and not the background behind its edge."""
    r = max(1, round(0.01 * min(mask.shape)))
    inner = cv2.erode(mask.astype(np.uint8), np.ones((2 * r + 1, 2 * r + 1), np.uint8)).astype(bool)
    if inner.sum() < 4 * n:
        inner = mask
    ys, xs = np.nonzero(inner)
    pixels = np.stack([xs + 0.5, ys + 0.5], axis=1)
    return pixels[farthest_point_sampling(pixels, np.asarray(hit_px, float), n)]


# ---------------------------------------------------------------------------------------- tracking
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
        return dict(winSize=(win, win), maxLevel=self.cfg.levels,
                    criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.01))

    def _flow(self, a: np.ndarray, b: np.ndarray, pts: np.ndarray, fb_max: float, lk: dict):
        """pts (N, 2) in a -> (positions in b, trusted mask)"""
        p0 = pts.reshape(-1, 1, 2).astype(np.float32) - 0.5  # OpenCV: pixel centres at integers
        p1, st1, _ = cv2.calcOpticalFlowPyrLK(a, b, p0, None, **lk)
        p0r, st2, _ = cv2.calcOpticalFlowPyrLK(b, a, p1, None, **lk)
        fb = np.linalg.norm((p0r - p0).reshape(-1, 2), axis=1)
        ok = (st1.ravel() == 1) & (st2.ravel() == 1) & (fb <= fb_max)
        return p1.reshape(-1, 2) + 0.5, ok

    def _support(self, gray: np.ndarray, region: np.ndarray, n: int) -> np.ndarray:
        if n <= 0:  # no support corners: the tool's motion from its keypoints alone
            return np.zeros((0, 2), np.float32)
        c = cv2.goodFeaturesToTrack(gray, n, self.cfg.support_quality, 2, mask=region.astype(np.uint8))
        return np.zeros((0, 2), np.float32) if c is None else c.reshape(-1, 2) + 0.5

    def track(self, frames: np.ndarray, points: np.ndarray, tool_mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """frames (T, H, W, 3) uint8, points (7, 2) on frame 0 ([hitting, target, 5 tool]), tool_mask
        (H, W) of frame 0 -> tracks (T, 7, 2) pixels and visible (T, 7) in {0, 1}. Offline: the target's
        template comes from the episode's per-pixel median image; otherwise `OnlineLK`, frame by frame."""
        grays = [cv2.cvtColor(np.ascontiguousarray(f), cv2.COLOR_RGB2GRAY) for f in frames]
        online = OnlineLK(self, frames[0], points, tool_mask, np.median(np.stack(grays), axis=0).astype(np.uint8))
        tracks = np.zeros((len(frames), len(points), 2), np.float32)
        visible = np.zeros((len(frames), len(points)), np.float32)
        tracks[0], visible[0] = online.points, online.visible
        for t in range(1, len(frames)):
            tracks[t], visible[t] = online.step(frames[t], gray=grays[t])
        return tracks, visible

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


class TargetMatcher:
    """The target point by template matching against its unoccluded appearance. The target sits on a
    scene object that the tool passes over (in the first frame it may already be under the tool), so
    frame-to-frame flow would be dragged along by the tool. The template is cut from the episode's
    per-pixel median image instead, where the moving robot and tool are absent as long as they cover
    the target for less than half the episode. When the best match in a window around the last
    position is poor (occluded), the point stays where it was, flagged not visible."""

    def __init__(self, gray0: np.ndarray, px: np.ndarray, size: int, min_score: float = 0.7):
        """gray0: the image to cut the template from (the median image), px: the annotated target"""
        self.r = max(3, round(0.05 * size))  # template half size, pixels
        self.search = max(4, round(0.1 * size))  # search window half size around the last position
        self.min_score = min_score
        pad = self.r + self.search
        self._pad = pad
        g = cv2.copyMakeBorder(gray0, pad, pad, pad, pad, cv2.BORDER_REPLICATE)
        h, w = gray0.shape[:2]
        cx = int(np.clip(np.floor(px[0]), 0, w - 1)) + pad
        cy = int(np.clip(np.floor(px[1]), 0, h - 1)) + pad
        self.offset = np.asarray(px, np.float64) - (np.floor(px) + 0.5)  # sub-pixel part of the click
        self.template = g[cy - self.r : cy + self.r + 1, cx - self.r : cx + self.r + 1].astype(np.float32)

    def __call__(self, gray: np.ndarray, last: np.ndarray) -> tuple[np.ndarray, float]:
        pad, r, s = self._pad, self.r, self.search
        g = cv2.copyMakeBorder(gray, pad, pad, pad, pad, cv2.BORDER_REPLICATE).astype(np.float32)
        # searched around the last position, kept on the image (a point that left it is searched from its edge)
        h, w = gray.shape[:2]
        cx = int(np.clip(np.floor(last[0]), 0, w - 1)) + pad
        cy = int(np.clip(np.floor(last[1]), 0, h - 1)) + pad
        window = g[cy - r - s : cy + r + s + 1, cx - r - s : cx + r + s + 1]
        score = cv2.matchTemplate(window, self.template, cv2.TM_CCOEFF_NORMED)
        _, best, _, (bx, by) = cv2.minMaxLoc(score)
        if not np.isfinite(best) or best < self.min_score:
            return np.asarray(last, np.float32), 0.0
        dx, dy = _subpixel(score, bx, by)
        centre = np.array([cx - pad + bx + dx - s + 0.5, cy - pad + by + dy - s + 0.5]) + self.offset
        return centre.astype(np.float32), 1.0


def _subpixel(score: np.ndarray, x: int, y: int) -> tuple[float, float]:
    """parabola fit through the peak and its neighbours, per axis"""
    def fit(lo, mid, hi):
        den = lo - 2 * mid + hi
        return 0.0 if abs(den) < 1e-9 else float(np.clip(0.5 * (lo - hi) / den, -0.5, 0.5))
    dx = fit(score[y, x - 1], score[y, x], score[y, x + 1]) if 0 < x < score.shape[1] - 1 else 0.0
    dy = fit(score[y - 1, x], score[y, x], score[y + 1, x]) if 0 < y < score.shape[0] - 1 else 0.0
    return dx, dy


class CoTracker:
    """CoTracker3 (offline) from a local torch-hub copy of facebookresearch/co-tracker; the weights
    must already be in torch's hub cache (~/.cache/torch/hub/checkpoints). Licence: CC BY-NC 4.0,
    research and non-commercial use only."""

    def __init__(self, hub_dir: str, device: str = "cpu"):
        import torch

        self.torch, self.device = torch, device
        try:
            self.model = torch.hub.load(hub_dir, "cotracker3_offline", source="local").to(device).eval()
        except Exception as e:  # noqa: BLE001 - a missing clone, import or checkpoint: all "fix the setup"
            raise ModelLoadError(f"--tracker cotracker: could not load CoTracker3 from {hub_dir} ({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}); clone "
                              f"facebookresearch/co-tracker there, pip install 'lerobot_policy_forge[cotracker]' "
                              f"and put scaled_offline.pth in torch's hub cache") from None

    def track(self, frames: np.ndarray, points: np.ndarray, tool_mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        torch = self.torch
        video = torch.from_numpy(frames).permute(0, 3, 1, 2)[None].float().to(self.device)
        queries = torch.zeros(1, len(points), 3, device=self.device)
        queries[0, :, 1:] = torch.from_numpy(np.asarray(points, np.float32) - 0.5)  # query frame 0
        with torch.no_grad():
            tracks, vis = self.model(video, queries=queries)
        return tracks[0].cpu().numpy() + 0.5, vis[0].cpu().numpy().astype(np.float32)
