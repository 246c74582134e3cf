"""The 5 tool keypoints of a tool mask: farthest point sampling seeded at the hitting point (Appx. A.1)."""

from __future__ import annotations

import cv2
import numpy as np

from lerobot_forge.keypoint_sampling import farthest_point_sampling
from lerobot_forge.spec import N_TOOL_KEYPOINTS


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
