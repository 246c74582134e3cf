"""FORGE's 7 keypoints in ToolHit (paper Appx. A.1): the hitting point and the target point from the
simulator, and 5 tool keypoints chosen on the tool mask by farthest point sampling seeded at the
hitting point, then fixed on the tool body so they are tracked exactly (the perfect-tracker
stand-in for the paper's CoTracker)."""

from __future__ import annotations

import mujoco
import numpy as np

from lerobot_forge.keypoint_sampling import farthest_point_sampling
from lerobot_forge.spec import N_KEYPOINTS, N_TOOL_KEYPOINTS

from .camera import pixel_ray, project


def choose_tool_keypoints(env) -> np.ndarray:
    """(5, 3) tool-frame points: FPS on the mask pixels seeded at the hitting point's pixel, each pixel
    cast into the scene onto the tool surface."""
    m, d = env.model, env.data
    ys, xs = np.nonzero(env.tool_mask())
    pixels = np.stack([xs + 0.5, ys + 0.5], axis=1)
    hit_px, _ = project(m, d, env.cam_id, env.hit_point_world()[None], env.height, env.width)
    order = farthest_point_sampling(pixels, hit_px[0], min(len(pixels), 4 * N_TOOL_KEYPOINTS))
    tool_pos, tool_rot = d.xpos[env.tool_body], d.xmat[env.tool_body].reshape(3, 3)
    local: list[np.ndarray] = []
    geomid = np.zeros(1, dtype=np.int32)
    for i in order:
        origin, direction = pixel_ray(m, d, env.cam_id, pixels[i], env.height, env.width)
        dist = mujoco.mj_ray(m, d, origin, direction, env._ray_groups, 1, -1, geomid)
        if dist < 0 or m.geom_bodyid[geomid[0]] != env.tool_body:
            continue  # a silhouette pixel whose centre ray grazes past the tool
        local.append(tool_rot.T @ (origin + dist * direction - tool_pos))
        if len(local) == N_TOOL_KEYPOINTS:
            break
    if len(local) < N_TOOL_KEYPOINTS:
        raise RuntimeError(f"only {len(local)} tool keypoints found on the {env.tool} mask; is the tool in view?")
    return np.array(local)


def keypoints_world(env) -> np.ndarray:
    """(7, 3) metres: hitting point, target point (cube top centre), 5 tool keypoints."""
    d = env.data
    tool_pos, tool_rot = d.xpos[env.tool_body], d.xmat[env.tool_body].reshape(3, 3)
    return np.vstack([env.hit_point_world(), env.target_top_world(), tool_pos + env.tool_keypoints_local @ tool_rot.T])


def project_keypoints(env) -> tuple[np.ndarray, np.ndarray]:
    """(7, 2) pixels and (7,) visibility (in the image and not occluded, by ray casts)."""
    m, d = env.model, env.data
    pts = keypoints_world(env)
    px, depth = project(m, d, env.cam_id, pts, env.height, env.width)
    inside = (depth > 0) & (px[:, 0] >= 0) & (px[:, 0] < env.width) & (px[:, 1] >= 0) & (px[:, 1] < env.height)
    cam = d.cam_xpos[env.cam_id]
    vec = pts - cam
    dist_pt = np.linalg.norm(vec, axis=1)
    geomid = np.full(N_KEYPOINTS, -1, dtype=np.int32)
    dist = np.full(N_KEYPOINTS, -1.0)
    mujoco.mj_multiRay(m, d, cam, (vec / dist_pt[:, None]).ravel(), env._ray_groups, 1, -1, geomid, dist,
                       None, N_KEYPOINTS, 10.0)
    hit_body = np.where(geomid >= 0, m.geom_bodyid[np.maximum(geomid, 0)], -1)
    # not occluded: nothing hit before the point, or the first hit is the point's own body within
    # the tool's thickness (points on the far face of a 3 cm book still count as visible)
    clear = (dist < 0) | (dist >= dist_pt - 0.005)
    own = (hit_body == env._keypoint_owner) & (dist >= dist_pt - 0.035)
    visible = (inside & (clear | own)).astype(np.float32)
    return px.astype(np.float32), visible
