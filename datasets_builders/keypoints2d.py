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
MIN_MASK_PIXELS = 20  # a mask under this is a speck: forge-convert-real refuses it, `auto` looks further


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
def _lk_forward_backward(a: np.ndarray, b: np.ndarray, p0: np.ndarray, fb_max: float, lk: dict,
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
        return dict(winSize=(win, win), maxLevel=self.cfg.levels,
                    criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.01))

    def _flow(self, a: np.ndarray, b: np.ndarray, pts: np.ndarray, fb_max: float, lk: dict):
        """pts (N, 2) in a -> (positions in b, trusted mask)"""
        p1, ok = _lk_forward_backward(a, b, pts.astype(np.float32) - 0.5, fb_max, lk)  # OpenCV: centres at integers
        return p1 + 0.5, ok

    def _support(self, gray: np.ndarray, region: np.ndarray, n: int) -> np.ndarray:
        if n <= 0:  # no support corners: the tool's motion from its keypoints alone
            return np.zeros((0, 2), np.float32)
        c = cv2.goodFeaturesToTrack(gray, n, self.cfg.support_quality, 2, mask=region.astype(np.uint8))
        return np.zeros((0, 2), np.float32) if c is None else c.reshape(-1, 2) + 0.5

    def online(self, frame0: np.ndarray, points: np.ndarray, tool_mask: np.ndarray,
               target_image: np.ndarray | None = None) -> "OnlineLK":
        return OnlineLK(self, frame0, points, tool_mask, target_image)

    def track(self, frames: np.ndarray, points: np.ndarray, tool_mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """frames (T, H, W, 3) uint8, points (7, 2) on frame 0 ([hitting, target, 5 tool]), tool_mask
        (H, W) of frame 0 -> tracks (T, 7, 2) pixels and visible (T, 7) in {0, 1}. Offline: the target's
        template comes from the episode's per-pixel median image; otherwise `OnlineLK`, frame by frame."""
        return _track_offline(self, frames, points, tool_mask)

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


# ---------------------------------------------------------------------------------------- motion mask
def _grid_tracks(grays: list, step: int, fb_max: float, lk: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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
        p1, ok = _lk_forward_backward(grays[t - 1], grays[t], pos[t - 1, idx] - 0.5, fb_max, lk)
        ok &= (p1[:, 0] >= 0) & (p1[:, 0] < w - 1) & (p1[:, 1] >= 0) & (p1[:, 1] < h - 1)
        pos[t, idx[ok]] = p1[ok] + 0.5
        alive[t, idx[ok]] = True
    return grid, pos, alive


def motion_mask(frames: np.ndarray, hit_px: np.ndarray, target_px: np.ndarray, iters: int = 5,
                extra_foreground: np.ndarray | None = None, min_motion_frac: float = 0.03) -> np.ndarray | None:
    """Tool mask (H, W) bool of frame 0 from the whole recording: the tool is what moves rigidly with the
    hitting point. A grid of points is tracked through the video; at a few frames, the grid points near
    the hitting point that moved are fitted with one rigid (similarity) motion, RANSAC; points that follow
    that motion vote tool, points that stay or move otherwise vote background (the table, the target, the
    arm's other links). The votes seed GrabCut (sure foreground / background), which places the boundary
    by colour. For a tool that looks like the scene (a white gripper over a white table) colour alone
    cannot; motion can. None when the hitting point barely moves in the recording, or the result is a speck
    (then: `grabcut_mask`)."""
    grays = [cv2.cvtColor(np.ascontiguousarray(f), cv2.COLOR_RGB2GRAY) for f in frames]
    h, w = grays[0].shape
    size = min(h, w)
    lk = LKTracker()._params(frames[0].shape)
    fb_max = max(0.5, 0.01 * size)
    step = max(2, round(size / 48))
    grid, pos, alive = _grid_tracks(grays, step, fb_max, lk)
    hit = np.asarray(hit_px, np.float32)
    near = np.linalg.norm(grid - hit, axis=1) <= 0.08 * size
    moved_min = min_motion_frac * size
    fg_votes = np.zeros(len(grid), int)
    bg_votes = np.zeros(len(grid), int)
    used = 0
    for t in np.unique(np.linspace(1, len(frames) - 1, 12).round().astype(int)):
        a = alive[t]
        disp = np.linalg.norm(pos[t] - grid, axis=1)
        seed = near & a & (disp >= moved_min)
        if seed.sum() < 4:
            continue
        m, inl = cv2.estimateAffinePartial2D(grid[seed], pos[t, seed], method=cv2.RANSAC,
                                             ransacReprojThreshold=max(1.0, 0.015 * size))
        if m is None or inl.sum() < 4:
            continue
        pred = grid @ m[:, :2].T + m[:, 2]
        err = np.linalg.norm(pos[t] - pred, axis=1)
        motion = np.linalg.norm(pred - grid, axis=1)  # how far the tool would have carried the point
        # chained flow drifts by a few pixels, so "follows" is judged against how far the point was carried
        fg_votes += a & (err <= np.maximum(0.02 * size, 0.25 * motion))
        bg_votes += a & (motion >= moved_min) & (err > np.maximum(0.04 * size, 0.5 * motion))
        used += 1
    if used == 0:
        return None
    fg = (fg_votes > bg_votes) & (fg_votes >= max(1, used // 3))
    bg = bg_votes > fg_votes
    m = np.full((h, w), cv2.GC_PR_BGD, np.uint8)
    hull = np.zeros((h, w), np.uint8)
    if fg.sum() >= 3:
        cv2.fillConvexPoly(hull, cv2.convexHull(np.floor(grid[fg]).astype(np.int32)), 1)
        m[hull.astype(bool)] = cv2.GC_PR_FGD
    r = max(1, step // 2)
    for (x, y) in np.floor(grid[bg]).astype(int):
        m[max(0, y - r) : y + r + 1, max(0, x - r) : x + r + 1] = cv2.GC_BGD
    m[_disk((h, w), np.asarray(target_px), 0.04 * size)] = cv2.GC_BGD
    for (x, y) in np.floor(grid[fg]).astype(int):
        m[y, x] = cv2.GC_FGD
    for p in [hit, *([] if extra_foreground is None else np.asarray(extra_foreground))]:
        m[_disk((h, w), p, max(1.5, 0.015 * size))] = cv2.GC_FGD
    bgd, fgd = np.zeros((1, 65)), np.zeros((1, 65))
    cv2.setRNGSeed(0)
    cv2.grabCut(np.ascontiguousarray(frames[0][..., ::-1]), m, None, bgd, fgd, iters, cv2.GC_INIT_WITH_MASK)
    out = ((m == cv2.GC_FGD) | (m == cv2.GC_PR_FGD)).astype(np.uint8)
    _, labels = cv2.connectedComponents(out, connectivity=8)
    comp = labels == labels[_to_index(hit)]
    return comp if comp.sum() >= max(20, 0.002 * h * w) else None  # a speck: no usable motion evidence


def static_pixels(frames: np.ndarray, threshold: int = 20) -> np.ndarray:
    """(H, W) bool: the pixels of frame 0 that look as in the recording's per-pixel median image (no colour
    channel differs by `threshold` or more), scene that never moved."""
    return np.abs(frames[0].astype(np.int16) - np.median(frames, axis=0).astype(np.int16)).max(axis=-1) < threshold


def static_fraction(static: np.ndarray, mask: np.ndarray) -> float:
    """The fraction of `mask` (a frame-0 tool mask) on `static_pixels`. A tool that strikes moves, so a mask
    that is mostly static took the background (the table under a white gripper)."""
    return float(static[mask].mean()) if mask.any() else 1.0


def auto_mask(frames: np.ndarray, hit_px: np.ndarray, target_px: np.ndarray,
              extra_foreground: np.ndarray | None = None, max_static: float = 0.5) -> tuple[np.ndarray, str]:
    """`--mask auto` (the default): GrabCut from the clicks, unless more than `max_static` of that mask never
    moves in the recording (`static_fraction`) or it is a speck (under MIN_MASK_PIXELS: the hitting point's
    finger tip alone); then `motion_mask`, if it is less static (or, for a speck, larger). -> (mask, which).
    The threshold was chosen on robosuite recordings and ToolHit renders; measured in
    benchmarks/tracking_offscene.py (which mask it picks, per episode) and tracking_accuracy.py."""
    gc = grabcut_mask(frames[0], hit_px, target_px, extra_foreground=extra_foreground)
    static = static_pixels(frames)
    static_gc = static_fraction(static, gc)
    speck = gc.sum() < MIN_MASK_PIXELS
    if static_gc <= max_static and not speck:
        return gc, "grabcut"
    mm = motion_mask(frames, hit_px, target_px, extra_foreground=extra_foreground)
    if mm is None or (mm.sum() <= gc.sum() if speck else static_fraction(static, mm) >= static_gc):
        return gc, "grabcut"
    return mm, "motion"


MASKS = ("auto", "grabcut", "motion")  # forge-convert-real --mask without a model (sam2 aside)


def make_mask(kind: str, frames: np.ndarray, hit_px: np.ndarray, target_px: np.ndarray,
              extra_foreground: np.ndarray | None = None) -> tuple[np.ndarray, str]:
    """The first-frame tool mask of `kind` (one of MASKS) -> (mask, the one it is: grabcut or motion).
    motion falls back to GrabCut where the recording gives no motion evidence."""
    if kind == "auto":
        return auto_mask(frames, hit_px, target_px, extra_foreground)
    if kind == "motion" and (m := motion_mask(frames, hit_px, target_px, extra_foreground=extra_foreground)) is not None:
        return m, "motion"
    return grabcut_mask(frames[0], hit_px, target_px, extra_foreground=extra_foreground), "grabcut"

class LocalRigidTracker:
    """`--tracker local`: every tool keypoint carried by the moving points around it, never tracked itself.

    A grid of points (every `step_frac` of the image side) within `radius_frac` of the 6 tool-group
    keypoints is tracked frame to frame with a small LK window (9 px at 128 px) and the forward-backward
    check. Each keypoint is then moved from its first-frame position by a similarity motion (LMedS) fitted
    since frame 0 to its `k` nearest surviving grid points among those that moved (at least `moving_frac`
    of the largest motion around it, and >= 1 px at 128 px): the camera is static, so what stays put near a
    tool keypoint is background. Points inside the tool mask count as nearer (`mask_weight`), so a good
    mask helps, but a bad one (a white gripper over a white table, GrabCut's mask taking the table) does
    not drag the keypoints onto the background as it drags LK's rigid motion. This removes LK's two
    failures on recordings unlike ToolHit's (benchmarks/tracking_offscene.py, docs/real_data.md): the
    hitting point lies on the tool's edge by construction, where LK's window sees mostly background and,
    along a straight edge, cannot tell the motion; and a small tool at 128 px drowns in a 15-px window.
    Two more checks keep it on the tool when frame-to-frame tracking loses it. `reacquire`: a lost grid
    point that carried a keypoint is looked for again, near where the keypoint's motion puts it, from the
    frame it was last seen in (a tool back from a short occlusion or from past the image's edge); a
    keypoint whose carriers are all lost is lost (not visible), not sent back to its frame-0 place by the
    background there. `redetect`: when fewer than half of the tool's frame-0 corners (anchors) are found
    where the fit puts them, the frame-0 template of the tool (turned by up to 20 degrees, scaled 0.85-1.2)
    is searched over the whole frame, and the tool's grid points move there if markedly more anchors
    confirm that place (LK from frame 0, checked back) than the current one (a tool that came back far
    from where it left, or points that slid off the tool onto the background along its silhouette).
    The first settings were chosen on robosuite recordings and ToolHit renders, the re-detection's on
    five recording sets (seeds 0, 100, 200 and two unseeded); reported on another (seed 300), recorded
    after every setting was fixed (docs/real_data.md).
    The target: `TargetMatcher`, as `LKTracker`."""

    def __init__(self, radius_frac: float = 0.24, step_frac: float = 3 / 128, k: int = 30, window_frac: float = 0.07,
                 fb_px: float = 1.3, moving_frac: float = 0.5, mask_weight: float = 2.0, model: str = "similarity",
                 reacquire: bool = True, reacquire_px: float = 32.0, reacquire_min: int = 6, reacquire_tol_px: float = 1.5,
                 redetect: bool = True, anchors: int = 64, verify_px: float = 3.0, redetect_score: float = 0.5,
                 redetect_angles: tuple = (-20, -10, 0, 10, 20), redetect_scales: tuple = (0.85, 1.0, 1.2)):
        self.radius_frac, self.step_frac, self.k, self.window_frac = radius_frac, step_frac, k, window_frac
        self.fb_px, self.moving_frac, self.mask_weight, self.model = fb_px, moving_frac, mask_weight, model
        self.reacquire, self.reacquire_px = reacquire, reacquire_px
        self.reacquire_min, self.reacquire_tol_px = reacquire_min, reacquire_tol_px
        self.redetect, self.anchors, self.verify_px, self.redetect_score = redetect, anchors, verify_px, redetect_score
        self.redetect_angles, self.redetect_scales = redetect_angles, redetect_scales

    def online(self, frame0: np.ndarray, points: np.ndarray, tool_mask: np.ndarray,
               target_image: np.ndarray | None = None) -> "OnlineLocal":
        return OnlineLocal(self, frame0, points, tool_mask, target_image)

    def track(self, frames: np.ndarray, points: np.ndarray, tool_mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return _track_offline(self, frames, points, tool_mask)


def _track_offline(tracker, frames: np.ndarray, points: np.ndarray, tool_mask: np.ndarray):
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


REF_FRAMES_BYTES = 64 << 20  # OnlineLocal's frames kept for re-acquisition: ~4,000 at 128 px, ~200 at 640 x 480


class OnlineLocal:
    """LocalRigidTracker one frame at a time (as OnlineLK for LKTracker)."""

    def __init__(self, tracker: LocalRigidTracker, frame0: np.ndarray, points: np.ndarray, tool_mask: np.ndarray,
                 target_image: np.ndarray | None = None):
        self.tr = tr = tracker
        self.gray = cv2.cvtColor(np.ascontiguousarray(frame0), cv2.COLOR_RGB2GRAY)
        self.h, self.w = h, w = self.gray.shape
        size = min(h, w)
        win = int(np.clip(round(tr.window_frac * size) // 2 * 2 + 1, 7, 31))
        self.lk = dict(winSize=(win, win), maxLevel=3, criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.01))
        self.fb_max, self.px = tr.fb_px * size / 128, size / 128  # thresholds in pixels of a 128-px image
        step = max(1, round(tr.step_frac * size))
        ys, xs = np.mgrid[step // 2 : h : step, step // 2 : w : step]
        grid = np.stack([xs.ravel(), ys.ravel()], axis=1).astype(np.float32)  # OpenCV pixel coordinates
        self.idx = np.array(TOOL_GROUP)
        self.points = np.asarray(points, np.float32).copy()
        self.p0 = self.points[self.idx] - 0.5
        near = np.linalg.norm(grid[:, None] - self.p0[None], axis=-1) <= tr.radius_frac * size
        self.s0, self.near = grid[near.any(axis=1)], near[near.any(axis=1)]
        in_mask = np.asarray(tool_mask, bool)[self.s0[:, 1].astype(int), self.s0[:, 0].astype(int)]
        self.weight = np.where(in_mask, tr.mask_weight, 1.0)
        self.cur, self.alive = self.s0.copy(), np.ones(len(self.s0), bool)
        self.last = self.p0.copy()
        # re-acquisition: each grid point's last sighting (position, frame), the frames still referenced,
        # each keypoint's last fitted motion since frame 0 and the keypoint each grid point belongs to
        self.t, self.frames = 0, {0: self.gray}
        self.ref_pos, self.ref_t = self.s0.copy(), np.zeros(len(self.s0), int)
        self.motion = np.tile(np.eye(2, 3, dtype=np.float64), (len(self.p0), 1, 1))
        self.owner = np.argmin(np.linalg.norm(self.s0[:, None] - self.p0[None], axis=-1), axis=1)
        self.carrier = np.zeros(len(self.s0), bool)  # grid points that have moved a keypoint (on the tool)
        self.in_mask = in_mask
        # re-detection: corners of the tool in frame 0 (appearance anchors) and the template around them
        self.gray0 = self.gray
        region = (np.asarray(tool_mask, bool) & (np.linalg.norm(
            np.stack(np.mgrid[0:h, 0:w][::-1], -1)[:, :, None] - self.p0[None, None], axis=-1).min(-1) <= tr.radius_frac * size))
        corners = cv2.goodFeaturesToTrack(self.gray0, tr.anchors, 0.05, max(2.0, 2 * self.px), mask=region.astype(np.uint8) * 255) \
            if tr.redetect and region.any() else None
        self.anc = np.zeros((0, 2), np.float32) if corners is None else corners.reshape(-1, 2).astype(np.float32)
        self.anc_owner = np.argmin(np.linalg.norm(self.anc[:, None] - self.p0[None], axis=-1), axis=1) if len(self.anc) else np.zeros(0, int)
        self._keep_anchors(np.ones(len(self.anc), bool))
        self.target = TargetMatcher(self.gray if target_image is None else target_image, points[TARGET], size)
        self.visible = self._inside(self.points).astype(np.float32)  # frame 0: the annotation itself

    def _inside(self, p: np.ndarray) -> np.ndarray:
        return (p[:, 0] >= 0) & (p[:, 0] < self.w) & (p[:, 1] >= 0) & (p[:, 1] < self.h)

    def step(self, frame: np.ndarray, gray: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The next frame (H, W, 3) uint8 -> keypoints (7, 2) pixels and visible (7,) in {0, 1}."""
        tr, lk = self.tr, self.lk
        b = gray if gray is not None else cv2.cvtColor(np.ascontiguousarray(frame), cv2.COLOR_RGB2GRAY)
        a = np.nonzero(self.alive)[0]
        if len(a):
            before = self.cur[a].copy()
            self.cur[a], self.alive[a] = _lk_forward_backward(self.gray, b, self.cur[a], self.fb_max, lk)
            lost = a[~self.alive[a]]
            if len(lost):  # last seen in the previous frame, there
                self.ref_pos[lost], self.ref_t[lost] = before[~self.alive[a]], self.t
                if self.carrier[lost].any():  # only tool points are looked for again
                    self.frames[self.t] = self.gray
                    self._bound_frames()
        seen = self._fit()
        if len(self.anc) >= tr.reacquire_min and self._redetect(b):  # (anchors can only be dropped)
            seen = self._fit()
        if tr.reacquire and not self.alive[self.carrier].all():
            self._reacquire(b, seen)
        pts, vis = self.points.copy(), self.visible.copy()
        pts[self.idx] = self.last + 0.5
        vis[self.idx] = self._inside(pts[self.idx]) & seen
        pts[TARGET], vis[TARGET] = self.target(b, self.points[TARGET])
        self.points, self.visible, self.gray = pts.astype(np.float32), vis.astype(np.float32), b
        self.t += 1
        return self.points.copy(), self.visible.copy()

    def _fit(self) -> np.ndarray:
        """Each tool keypoint moved by the grid points around it that moved -> seen (6,) bool"""
        tr = self.tr
        moved = self.cur - self.s0
        seen = np.zeros(len(self.p0), bool)
        for i, p in enumerate(self.p0):
            nb = np.nonzero(self.alive & self.near[:, i])[0]
            if len(nb) < 3:
                continue  # lost: stays where it was, not visible
            mag = np.linalg.norm(moved[nb], axis=1)
            moving = nb[mag >= max(self.px, tr.moving_frac * mag.max())]
            if len(moving) >= 3:
                self.carrier[moving] = True
            elif tr.reacquire and self.carrier[self.near[:, i]].any() and not (self.alive & self.carrier)[nb].any():
                continue  # every point that carried it is lost (the tool left the image): lost, not back at frame 0
            cand = moving if len(moving) >= 3 else nb
            chosen = cand[np.argsort(np.linalg.norm(self.s0[cand] - p, axis=1) / self.weight[cand])[: tr.k]]
            m = None
            if tr.model == "similarity" and len(chosen) >= 4:
                m, _ = cv2.estimateAffinePartial2D(self.s0[chosen], self.cur[chosen], method=cv2.LMEDS)
            if m is None:
                m = np.hstack([np.eye(2), np.median(moved[chosen], axis=0)[:, None]])
            self.last[i], self.motion[i] = p @ m[:, :2].T + m[:, 2], m
            seen[i] = True
        return seen

    def _from_frame0(self, b: np.ndarray, src: np.ndarray, guess: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """LK from frame 0's points src (N, 2) into b, started at guess (N, 2), checked back to frame 0 ->
        (found (N, 2), ok (N,): both passes found it, the way back (started at src) within the FB threshold,
        and it stayed within `verify_px` of the guess)"""
        if not len(src):
            return np.zeros((0, 2), np.float32), np.zeros(0, bool)
        # one pyramid level: the guess is a few pixels off at most, and coarse levels would match the whole
        # scene (its background is not frame 0's any more) and pull the points away from it
        p1, ok = _lk_forward_backward(self.gray0, b, src, self.fb_max, {**self.lk, "maxLevel": 1}, guess)
        return p1, ok & (np.linalg.norm(p1 - guess, axis=1) <= self.tr.verify_px * self.px)

    def _keep_anchors(self, keep: np.ndarray) -> None:
        """keeps the anchors `keep` (bool) and cuts the template around them from frame 0"""
        self.anc, self.anc_owner = self.anc[keep], self.anc_owner[keep]
        self.templates = []  # (template, the frame-0 -> template motion): the tool turned and scaled in the image
        if len(self.anc) >= self.tr.reacquire_min:
            # searched at <= 128 px on the short side: 15 templates over a 640-px frame would cost ~10x more
            self.search_f = f = min(1.0, 128 / min(self.h, self.w))
            g0 = self.gray0 if f == 1 else cv2.resize(self.gray0, None, fx=f, fy=f, interpolation=cv2.INTER_AREA)
            anc = (self.anc + 0.5) * f - 0.5
            pad = 4
            lo, hi = anc.min(0) - pad, anc.max(0) + pad
            centre, half = (lo + hi) / 2, (hi - lo) / 2
            for angle in self.tr.redetect_angles:
                for scale in self.tr.redetect_scales:
                    m = cv2.getRotationMatrix2D((float(centre[0]), float(centre[1])), angle, scale)
                    hw = np.ceil(half * scale).astype(int)
                    m[:, 2] += hw - centre  # the template's top-left corner at (0, 0)
                    t = cv2.warpAffine(g0, m, (int(2 * hw[0] + 1), int(2 * hw[1] + 1)), flags=cv2.INTER_LINEAR,
                                       borderMode=cv2.BORDER_REPLICATE)
                    if t.shape[0] < g0.shape[0] and t.shape[1] < g0.shape[1]:
                        self.templates.append((t, m))

    def _redetect(self, b: np.ndarray) -> bool:
        """Finds the tool again where frame-to-frame tracking has lost it or slid off it (onto the background
        along its silhouette, which the forward-backward check cannot see): the frame-0 template of the tool
        is matched over the whole frame, and the tool's frame-0 corners (anchors) are looked for there and
        where the current fit puts them, each with LK from frame 0 and checked back. When markedly more
        anchors confirm the template's place (at least `reacquire_min`, twice the current fit's, one
        similarity motion by RANSAC) and it is not the current one, the tool's grid points are moved there
        (where LK from frame 0 confirms them; the carriers it does not confirm are dropped if they contradict
        the new place) -> True. Whenever the
        current fit is confirmed as well, nothing changes: a tool that has turned in depth since frame 0
        confirms neither, and frame-to-frame tracking goes on."""
        tr, px = self.tr, self.px
        m = self.motion[self.anc_owner]
        cur = np.einsum("nij,nj->ni", m[:, :, :2], self.anc) + m[:, :, 2]
        away = np.nonzero(np.linalg.norm(cur - self.anc, axis=1) > 2 * tr.verify_px * px)[0]
        if len(away):
            # its keypoint has moved away from where it was in frame 0: an anchor still found there is
            # background (a mask that took some of the table), dropped, or the template would find the tool home
            still = np.zeros(len(self.anc), bool)
            still[away] = self._from_frame0(b, self.anc[away], self.anc[away])[1]
            if still.any():
                self._keep_anchors(~still)
                if len(self.anc) < tr.reacquire_min:
                    return False
                cur = cur[~still]
        ok_cur = self._from_frame0(b, self.anc, cur)[1]
        n_cur = int(ok_cur.sum())
        if n_cur >= len(self.anc) // 2:
            return False  # the current fit holds: no search
        if not self.templates:
            return False
        f = self.search_f
        bs = b if f == 1 else cv2.resize(b, None, fx=f, fy=f, interpolation=cv2.INTER_AREA)
        best = max(((cv2.minMaxLoc(cv2.matchTemplate(bs, t, cv2.TM_CCOEFF_NORMED))[1:4:2], m) for t, m in self.templates),
                   key=lambda x: x[0][0])
        (score, loc), m = best
        if score < tr.redetect_score:
            return False
        anc = (self.anc + 0.5) * f - 0.5
        guess = ((anc @ m[:, :2].T + m[:, 2] + np.array(loc, np.float32) + 0.5) / f - 0.5).astype(np.float32)
        found, ok = self._from_frame0(b, self.anc, guess)
        if ok.sum() < tr.reacquire_min:
            return False
        M, inl = cv2.estimateAffinePartial2D(self.anc[ok], found[ok], method=cv2.RANSAC,
                                             ransacReprojThreshold=tr.reacquire_tol_px * px)
        if M is None:
            return False
        # evidence: only the anchors that the two places put apart tell them apart
        apart = np.linalg.norm(self.anc @ M[:, :2].T + M[:, 2] - cur, axis=1) > tr.verify_px * px
        n_new = int((apart[ok] & (inl.ravel() == 1)).sum())
        if n_new < max(tr.reacquire_min, 2 * int((ok_cur & apart).sum()) + 1):
            return False
        cand = np.nonzero(self.carrier | self.in_mask)[0]
        g, okg = self._from_frame0(b, self.s0[cand], self.s0[cand] @ M[:, :2].T + M[:, 2])
        if okg.sum() < tr.reacquire_min:
            return False
        # the carriers that contradict the new place are dropped; those that agree with it stay (a tool turned
        # in depth since frame 0 confirms few of them from frame 0, but they still carry it frame to frame)
        off = np.linalg.norm(self.cur[cand] - (self.s0[cand] @ M[:, :2].T + M[:, 2]), axis=1) > 2 * tr.verify_px * px
        drop = cand[~okg & self.carrier[cand] & (off | ~self.alive[cand])]
        self.cur[cand[okg]], self.alive[cand[okg]], self.carrier[cand[okg]] = g[okg], True, True
        self.alive[drop], self.carrier[drop] = False, False
        self.motion[:] = M
        return True

    def _bound_frames(self) -> None:
        """Keeps the frames that lost points were last seen in within `REF_FRAMES_BYTES` (a long episode at
        640 px would otherwise keep hundreds): the points last seen in the oldest ones are not looked for
        again (the re-detection can still bring them back)."""
        while len(self.frames) > 2 and sum(g.nbytes for g in self.frames.values()) > REF_FRAMES_BYTES:
            oldest = min(t for t in self.frames if t != 0)
            self.carrier[~self.alive & (self.ref_t == oldest)] = False
            del self.frames[oldest]

    def _reacquire(self, b: np.ndarray, seen: np.ndarray) -> None:
        """Brings lost tool points back when the tool shows again (it left the image, was occluded, LK lost
        it), for the next frames' fits: a lost grid point that has carried a keypoint (it moved with the
        tool) is looked for with LK from the frame it was last seen in, starting where its keypoint's motion
        since frame 0 puts it now (the last one fitted, for a keypoint with no support left), and checked
        back (forward-backward). It comes back if it lies within `reacquire_tol_px` of that motion (a
        keypoint still tracked this frame), or (a lost keypoint, whose last motion is stale) if at least
        `reacquire_min` found points of the keypoint agree on one similarity motion (RANSAC): a few points
        matched on a plain table do not bring a keypoint back."""
        tr, px = self.tr, self.px
        dead = np.nonzero(~self.alive & self.carrier)[0]
        m = self.motion[self.owner[dead]]
        pred = np.einsum("nij,nj->ni", m[:, :, :2], self.s0[dead]) + m[:, :, 2]
        half = self.lk["winSize"][0] / 2
        inside = (pred[:, 0] >= half) & (pred[:, 0] < self.w - half) & (pred[:, 1] >= half) & (pred[:, 1] < self.h - half)
        dead, pred = dead[inside], pred[inside].astype(np.float32)
        found, ok = np.zeros((len(dead), 2), np.float32), np.zeros(len(dead), bool)
        for t in np.unique(self.ref_t[dead]):
            sel = np.nonzero(self.ref_t[dead] == t)[0]
            found[sel], ok[sel] = _lk_forward_backward(self.frames[t], b, self.ref_pos[dead[sel]], self.fb_max, self.lk, pred[sel])
        tol = tr.reacquire_tol_px * px
        for i in np.unique(self.owner[dead[ok]]):
            cand = np.nonzero(ok & (self.owner[dead] == i))[0]
            if seen[i]:
                back = np.linalg.norm(found[cand] - pred[cand], axis=1) <= tol
            else:
                near = np.linalg.norm(found[cand] - pred[cand], axis=1) <= tr.reacquire_px * px
                cand = cand[near]
                if len(cand) < tr.reacquire_min:
                    continue
                mi, inl = cv2.estimateAffinePartial2D(self.s0[dead[cand]], found[cand], method=cv2.RANSAC,
                                                      ransacReprojThreshold=tol)
                back = np.zeros(len(cand), bool) if mi is None else inl.ravel() == 1
                if back.sum() < tr.reacquire_min:
                    continue
            j = dead[cand[back]]
            self.cur[j], self.alive[j] = found[cand[back]], True
        still = set(self.ref_t[~self.alive & self.carrier].tolist())
        self.frames = {t: g for t, g in self.frames.items() if t in still or t == 0}


# ---------------------------------------------------------------------------------------- registry
# forge-convert-real --tracker: the offline trackers (CoTracker aside), by name
TRACKERS = {"lk": LKTracker, "local": LocalRigidTracker}
DEFAULT_TRACKER = "local"  # benchmarks/tracking_offscene.py and tracking_accuracy.py, docs/real_data.md


def make_tracker(name: str, **kw):
    return TRACKERS[name](**kw)
