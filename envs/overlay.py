"""What ToolHit's env.render() draws over the camera image: the designated hitting point, the target and
a keypoint plan. Colours (RGB) as forge-visualize and forge-dataset-viz: hitting point blue, target red,
tool points green.
"""

from __future__ import annotations

import cv2
import numpy as np

from lerobot_forge.spec import N_TOOL_KEYPOINTS

HIT, TARGET, TOOL = (30, 60, 255), (255, 40, 40), (40, 220, 60)
COLOURS = [HIT, TARGET] + [TOOL] * N_TOOL_KEYPOINTS  # one per keypoint, in lerobot_forge.spec.KEYPOINT_NAMES order


def to_visualization_pixels(points: np.ndarray, obs_hw: tuple[int, int], vis_hw: tuple[int, int]) -> np.ndarray:
    """Pixels of an (obs_h, obs_w) image of the camera -> the same points in a (vis_h, vis_w) image of it.
    MuJoCo's fovy is vertical, so the focal length scales with the height and x is measured from the centre."""
    (oh, ow), (vh, vw) = obs_hw, vis_hw
    s = vh / oh
    out = np.array(points, dtype=np.float64, copy=True)
    out[..., 0] = vw / 2.0 + (out[..., 0] - ow / 2.0) * s
    out[..., 1] = out[..., 1] * s
    return out


def _pt(p) -> tuple[int, int]:
    return int(round(float(p[0]))), int(round(float(p[1])))


def draw_overlay(frame: np.ndarray, hit=None, target=None, plan: np.ndarray | None = None,
                 plan_points: list[int] | None = None) -> np.ndarray:
    """`frame` (H, W, 3) uint8 with rings at `hit` and `target` (pixels, or None) and `plan` (T, K, 2) as one
    polyline per tracked point, `plan_points` naming which keypoint each track is (default: all 7 in order)."""
    img = np.ascontiguousarray(frame).copy()
    r = max(3, img.shape[0] // 48)
    thick = max(1, img.shape[0] // 192)
    if plan is not None and len(plan):
        points = plan_points if plan_points is not None else list(range(plan.shape[1]))
        for j, k in enumerate(points):
            colour = COLOURS[k] if k < len(COLOURS) else TOOL
            track = np.round(plan[:, j]).astype(np.int32).reshape(-1, 1, 2)
            cv2.polylines(img, [track], False, colour, thick, cv2.LINE_AA)
            cv2.circle(img, _pt(plan[-1, j]), max(2, r // 2), colour, -1, cv2.LINE_AA)
    for p, colour in ((target, TARGET), (hit, HIT)):
        if p is not None and np.all(np.isfinite(p)):
            cv2.circle(img, _pt(p), r, (255, 255, 255), thick + 2, cv2.LINE_AA)
            cv2.circle(img, _pt(p), r, colour, thick, cv2.LINE_AA)
    return img
