"""Pinhole geometry of a MuJoCo camera: world points -> pixels and pixels -> rays.

Pixel convention everywhere: `(x, y)` with x to the right and y down, in pixels of an (H, W) image,
the centre of the top-left pixel at (0.5, 0.5) (so the image centre is (W/2, H/2)).
"""

from __future__ import annotations

import mujoco
import numpy as np


def focal_px(model: mujoco.MjModel, cam_id: int, height: int) -> float:
    """Focal length in pixels for an image `height` pixels tall (MuJoCo's fovy is vertical)."""
    return 0.5 * height / np.tan(np.deg2rad(model.cam_fovy[cam_id]) / 2.0)


def project(
    model: mujoco.MjModel, data: mujoco.MjData, cam_id: int, points: np.ndarray, height: int, width: int
) -> tuple[np.ndarray, np.ndarray]:
    """World points (N, 3) metres -> pixels (N, 2) and depth along the optical axis (N,) metres.

    MuJoCo cameras look along their local -z with y up; image y points down."""
    f = focal_px(model, cam_id, height)
    rel = np.asarray(points, dtype=np.float64) - data.cam_xpos[cam_id]
    cam = rel @ data.cam_xmat[cam_id].reshape(3, 3)  # world -> camera frame
    depth = -cam[:, 2]
    safe = np.where(np.abs(depth) < 1e-9, 1e-9, depth)
    px = np.stack([width / 2.0 + f * cam[:, 0] / safe, height / 2.0 - f * cam[:, 1] / safe], axis=1)
    return px, depth


def pixel_ray(
    model: mujoco.MjModel, data: mujoco.MjData, cam_id: int, pixel: np.ndarray, height: int, width: int
) -> tuple[np.ndarray, np.ndarray]:
    """The world ray (origin, unit direction) through a pixel position (x right, y down)."""
    f = focal_px(model, cam_id, height)
    d_cam = np.array([(pixel[0] - width / 2.0) / f, -(pixel[1] - height / 2.0) / f, -1.0])
    d = data.cam_xmat[cam_id].reshape(3, 3) @ d_cam
    return data.cam_xpos[cam_id].copy(), d / np.linalg.norm(d)
