"""The target point: template matching against its unoccluded appearance (the trackers' shared rule)."""

from __future__ import annotations

import cv2
import numpy as np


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
