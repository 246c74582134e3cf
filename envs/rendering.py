"""The agentview camera's offscreen renders in ToolHit: observation images, segmentation and depth
buffers at the observation size, and env.render()'s visualization frame with the points drawn."""

from __future__ import annotations

import mujoco
import numpy as np

from .camera import project
from .keypoints import keypoints_world


def new_renderer(model: mujoco.MjModel, height: int, width: int) -> mujoco.Renderer:
    r = mujoco.Renderer(model, height, width)
    r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
    r.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
    r.scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = False
    return r


def _state_key(data: mujoco.MjData) -> tuple:
    """What a render of `data` depends on that changes while the model stands still: the clock, the joints
    and the mocap bodies (the target cube)."""
    return data.time, data.qpos.tobytes(), data.mocap_pos.tobytes(), data.mocap_quat.tobytes()


class CameraViews:
    """The camera's two renderers, each made on first use: at the observation size (what the policy
    sees, and the segmentation / depth buffers) and at the visualization size (env.render()). When the
    two sizes are one, env.render() reuses the observation frame of the same state instead of rendering
    it again: the same camera, scene options and renderer flags give the same pixels, and an offscreen
    render (llvmpipe) is ~2.6 ms, most of a rendered step in lerobot-eval."""

    def __init__(self, model: mujoco.MjModel, cam_id: int, scene_option: mujoco.MjvOption,
                 obs_hw: tuple[int, int], vis_hw: tuple[int, int]):
        self.model, self.cam_id, self.scene_option = model, cam_id, scene_option
        self.obs_hw, self.vis_hw = obs_hw, vis_hw
        self._obs: mujoco.Renderer | None = None
        self._vis: mujoco.Renderer | None = None
        self._last: tuple[tuple, np.ndarray] | None = None  # (state key, the last observation frame)

    def _obs_renderer(self) -> mujoco.Renderer:
        if self._obs is None:
            self._obs = new_renderer(self.model, *self.obs_hw)
        return self._obs

    def rgb(self, data: mujoco.MjData) -> np.ndarray:
        """(H, W, 3) uint8 at the observation size."""
        r = self._obs_renderer()
        r.update_scene(data, camera=self.cam_id, scene_option=self.scene_option)
        frame = r.render().copy()
        self._last = (_state_key(data), frame)
        return frame

    def buffer(self, data: mujoco.MjData, kind: str) -> np.ndarray:
        """The `kind` ('segmentation' or 'depth') buffer at the observation size."""
        r = self._obs_renderer()
        getattr(r, f"enable_{kind}_rendering")()
        try:
            r.update_scene(data, camera=self.cam_id, scene_option=self.scene_option)
            return r.render().copy()
        finally:
            getattr(r, f"disable_{kind}_rendering")()

    def vis_rgb(self, data: mujoco.MjData) -> np.ndarray:
        """(vis_H, vis_W, 3) uint8 at the visualization size, nothing drawn."""
        if self.vis_hw == self.obs_hw and self._last is not None and self._last[0] == _state_key(data):
            return self._last[1].copy()
        if self._vis is None:
            self._vis = new_renderer(self.model, *self.vis_hw)
        self._vis.update_scene(data, camera=self.cam_id, scene_option=self.scene_option)
        return self._vis.render().copy()

    def close(self) -> None:
        self._last = None
        for name in ("_obs", "_vis"):
            r = getattr(self, name)
            if r is not None:
                r.close()
                setattr(self, name, None)


def visualization_frame(env) -> np.ndarray:
    """env.render()'s frame: the camera at the visualization size with the designated hitting point
    (blue ring), the target (red ring) and the plan of env.set_plan(), if any, drawn."""
    from .overlay import draw_overlay, to_visualization_pixels

    frame = env._camera.vis_rgb(env.data)
    pts = keypoints_world(env)[:2]
    px, depth = project(env.model, env.data, env.cam_id, pts, env.vis_height, env.vis_width)
    plan = None
    if env._plan is not None:
        plan = to_visualization_pixels(env._plan, (env.height, env.width), (env.vis_height, env.vis_width))
    return draw_overlay(frame, hit=px[0] if depth[0] > 0 else None, target=px[1] if depth[1] > 0 else None,
                        plan=plan, plan_points=env._plan_points)
