"""The first-frame tool masks of forge-convert-real (paper Appx. A.1): GrabCut from the clicks, the
motion mask (what moves rigidly with the hitting point), `--mask auto`'s choice between them, and the
optional SAM2 masker. Pixels: `(x, y)`, x right, y down, pixel centres at half-integers."""

from __future__ import annotations

import cv2
import numpy as np

from .base import ModelLoadError, disk, to_index
from .lk import LKTracker, grid_tracks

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
    m[disk((h, w), hit_px, 0.3 * size)] = cv2.GC_PR_FGD
    m[disk((h, w), target_px, 0.04 * size)] = cv2.GC_BGD
    border = max(1, size // 64)
    m[:border], m[-border:], m[:, :border], m[:, -border:] = cv2.GC_BGD, cv2.GC_BGD, cv2.GC_BGD, cv2.GC_BGD
    for p in [hit_px, *([] if extra_foreground is None else np.asarray(extra_foreground) * up)]:
        m[disk((h, w), p, max(1.5, 0.015 * size))] = cv2.GC_FGD
    bgd, fgd = np.zeros((1, 65)), np.zeros((1, 65))
    cv2.setRNGSeed(0)  # GrabCut's colour models start from k-means on OpenCV's global RNG: same input, same mask
    cv2.grabCut(np.ascontiguousarray(image[..., ::-1]), m, None, bgd, fgd, iters, cv2.GC_INIT_WITH_MASK)
    fg = ((m == cv2.GC_FGD) | (m == cv2.GC_PR_FGD)).astype(np.uint8)
    _, labels = cv2.connectedComponents(fg, connectivity=8)
    comp = labels == labels[to_index(hit_px)]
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
    grid, pos, alive = grid_tracks(grays, step, fb_max, lk)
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
    m[disk((h, w), np.asarray(target_px), 0.04 * size)] = cv2.GC_BGD
    for (x, y) in np.floor(grid[fg]).astype(int):
        m[y, x] = cv2.GC_FGD
    for p in [hit, *([] if extra_foreground is None else np.asarray(extra_foreground))]:
        m[disk((h, w), p, max(1.5, 0.015 * size))] = cv2.GC_FGD
    bgd, fgd = np.zeros((1, 65)), np.zeros((1, 65))
    cv2.setRNGSeed(0)
    cv2.grabCut(np.ascontiguousarray(frames[0][..., ::-1]), m, None, bgd, fgd, iters, cv2.GC_INIT_WITH_MASK)
    out = ((m == cv2.GC_FGD) | (m == cv2.GC_PR_FGD)).astype(np.uint8)
    _, labels = cv2.connectedComponents(out, connectivity=8)
    comp = labels == labels[to_index(hit)]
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
