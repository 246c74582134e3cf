"""ToolHit-v0: strike a target cube with the designated hitting point of a tool held by a Franka Panda.

The paper's simulation benchmark (FORGE, Sec. 4.1, Fig. 3, Appx. A): 7 tools x 3 settings, a
randomised target cube and a hitting point sampled along the tool's boundary (`hitpoints.py`), each
with its own strike pitch. Scoring in `scoring.py`, keypoints in `keypoints.py`.

Action (7,) float32 in [-1, 1], robomimic/robosuite OSC_POSE convention at 20 Hz:
    [dx, dy, dz] * 0.05 m, [rx, ry, rz] (axis-angle, world frame) * 0.5 rad, gripper (-1 open, +1 closed).
It is tracked by damped-least-squares differential IK into joint targets for the Panda's joint PD
actuators, which MuJoCo integrates for 25 physics steps of 2 ms.

Observation (Dict):
    pixels/agentview   (H, W, 3) uint8          front camera (only when obs_type has "pixels")
    agent_pos          (23,) float32            joint pos (7), joint vel (7), grip-site pos (3),
                                                grip-site quat wxyz (4), finger positions (2)
    keypoints          (7, 2) float32 pixels    [hitting point, target point, 5 tool keypoints], x right, y down
    keypoints_visible  (7,) float32             1 if the point is in the image and not occluded
    environment_state  (4,) float32 pixels      [hit_x, hit_y, target_x, target_y] of the first frame,
                                                constant through the episode: what every method is told
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

# the task's constants are lerobot_forge.spec's (re-exported: gym_toolhit.toolhit.STATE_NAMES and the like)
from lerobot_forge.spec import (  # noqa: F401
    AGENT_POS_DIM,
    ENV_STATE_DIM,
    N_KEYPOINTS,
    N_TOOL_KEYPOINTS,
    SETTINGS,
    STATE_NAMES,
    TOOLS,
    task_description,
)

from . import keypoints as kp, kinematics as kin, start
from .config import check_args, default_config
from .hitpoints import boundary_table, hit_point_local
from .rendering import CameraViews, visualization_frame
from .scene import GROUP_PANDA_COLLISION, GROUP_PANDA_VISUAL, GROUP_SCENE, build_model
from .scoring import StrikeJudge
from .state import restore, snapshot
from .tools import TOOL_SPECS


class ToolHitEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(
        self,
        tool: str = "hammer",
        setting: int = 1,
        obs_type: str = "pixels_agent_pos",
        observation_height: int = 128,
        observation_width: int = 128,
        render_mode: str | None = "rgb_array",
        visual_meshes: bool = False,
        max_episode_steps: int | None = None,
        success_rule: str = "strict",
        visualization_height: int = 256,
        visualization_width: int = 256,
    ):
        check_args(tool, setting, obs_type, render_mode, observation_height, observation_width,
                   visualization_height, visualization_width, success_rule)
        self._init_kwargs = {
            "tool": tool, "setting": setting, "obs_type": obs_type, "observation_height": observation_height,
            "observation_width": observation_width, "render_mode": render_mode, "visual_meshes": visual_meshes,
            "max_episode_steps": max_episode_steps, "success_rule": success_rule,
            "visualization_height": visualization_height, "visualization_width": visualization_width,
        }
        self.cfg = default_config()
        self.tool = tool
        self.setting = int(setting)
        self.obs_type = obs_type
        self.render_mode = render_mode
        self.height, self.width = observation_height, observation_width
        # env.render() (what lerobot-eval records): LeRobot's visualization_width/height convention
        self.vis_height, self.vis_width = visualization_height, visualization_width
        self._plan: np.ndarray | None = None  # (H, K, 2) observation pixels, set_plan()
        self._plan_points: list[int] | None = None
        self.spec_tool = TOOL_SPECS[tool]
        # gym.make wraps the env in TimeLimit (max_episode_steps at registration, or gym.make's own);
        # constructed directly, the env truncates itself only if given a limit
        self._max_episode_steps = max_episode_steps
        self.task = f"{tool}_setting{setting}"
        self.task_description = task_description(tool)

        self.model = build_model(self.spec_tool)
        # the offscreen framebuffer (640 x 480 by default) must hold the requested image
        vis = self.model.vis.global_
        vis.offwidth = max(vis.offwidth, self.width, self.vis_width)
        vis.offheight = max(vis.offheight, self.height, self.vis_height)
        self.data = mujoco.MjData(self.model)
        self._n_substeps = int(round(self.cfg["ctrl_dt"] / self.model.opt.timestep))
        self._lookup_ids()
        self._scene_option = mujoco.MjvOption()
        self._scene_option.geomgroup[:] = 0
        self._scene_option.geomgroup[GROUP_SCENE] = 1
        self._scene_option.geomgroup[GROUP_PANDA_VISUAL if visual_meshes else GROUP_PANDA_COLLISION] = 1
        self._ray_groups = np.array(self._scene_option.geomgroup, dtype=np.uint8)
        self._camera = CameraViews(self.model, self.cam_id, self._scene_option, (self.height, self.width),
                                   (self.vis_height, self.vis_width))
        self.judge = StrikeJudge(self._is_tool_geom, self.pad_geoms, self.target_geom, self.cfg, success_rule)
        self.hit_table = boundary_table(self.spec_tool)  # rows [x, z, strike pitch, weight], tool frame
        self._start_q, self._tool_in_site = start.start_configuration(self)

        self.action_space = spaces.Box(-1.0, 1.0, shape=(7,), dtype=np.float32)
        obs_spaces: dict[str, spaces.Space] = {
            "agent_pos": spaces.Box(-np.inf, np.inf, shape=(AGENT_POS_DIM,), dtype=np.float32),
            "keypoints": spaces.Box(-np.inf, np.inf, shape=(N_KEYPOINTS, 2), dtype=np.float32),
            "keypoints_visible": spaces.Box(0.0, 1.0, shape=(N_KEYPOINTS,), dtype=np.float32),
            "environment_state": spaces.Box(-np.inf, np.inf, shape=(ENV_STATE_DIM,), dtype=np.float32),
        }
        if "pixels" in obs_type:
            obs_spaces["pixels"] = spaces.Dict(
                {"agentview": spaces.Box(0, 255, shape=(self.height, self.width, 3), dtype=np.uint8)}
            )
        self.observation_space = spaces.Dict(obs_spaces)

        # episode state (set by reset)
        self.hit_index = 0
        self.tool_keypoints_local = np.zeros((N_TOOL_KEYPOINTS, 3))
        self._steps = 0
        self._no_grip_steps = 0
        self._terminated = False  # set by a terminating step; step() then asks for reset()
        self._last_frame: np.ndarray | None = None
        self._env_state = np.zeros(ENV_STATE_DIM, dtype=np.float32)

    # ------------------------------------------------------------------ model lookups
    def _lookup_ids(self) -> None:
        m = self.model
        name2id = lambda t, n: mujoco.mj_name2id(m, t, n)  # noqa: E731
        self.grip_site = name2id(mujoco.mjtObj.mjOBJ_SITE, "grip")
        self.cam_id = name2id(mujoco.mjtObj.mjOBJ_CAMERA, "agentview")
        self.tool_body = name2id(mujoco.mjtObj.mjOBJ_BODY, "tool")
        self.target_body = name2id(mujoco.mjtObj.mjOBJ_BODY, "target")
        self.target_mocap = int(m.body_mocapid[self.target_body])
        self.target_geom = name2id(mujoco.mjtObj.mjOBJ_GEOM, "target_cube")
        self.table_geom = name2id(mujoco.mjtObj.mjOBJ_GEOM, "table")
        self.pad_geoms = np.array([name2id(mujoco.mjtObj.mjOBJ_GEOM, n) for n in ("left_pad", "right_pad")])
        self.tool_geoms = np.flatnonzero(m.geom_bodyid == self.tool_body)
        # geom id -> flag lookups, so a contact check is one fancy-index per physics chunk
        self._is_tool_geom = m.geom_bodyid == self.tool_body
        self._keypoint_owner = np.array([self.tool_body, self.target_body] + [self.tool_body] * N_TOOL_KEYPOINTS)
        self.hit_site = name2id(mujoco.mjtObj.mjOBJ_SITE, "hit")
        joint_names = [f"joint{i}" for i in range(1, 8)]
        jids = [name2id(mujoco.mjtObj.mjOBJ_JOINT, n) for n in joint_names]
        self.arm_qadr = np.array([m.jnt_qposadr[j] for j in jids])
        self.arm_dofadr = np.array([m.jnt_dofadr[j] for j in jids])
        self.arm_range = m.jnt_range[jids].copy()
        fids = [name2id(mujoco.mjtObj.mjOBJ_JOINT, n) for n in ("finger_joint1", "finger_joint2")]
        self.finger_qadr = np.array([m.jnt_qposadr[j] for j in fids])
        tj = name2id(mujoco.mjtObj.mjOBJ_JOINT, "tool_free")
        self.tool_qadr = int(m.jnt_qposadr[tj])
        self.tool_dofadr = int(m.jnt_dofadr[tj])

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        m, d, cfg = self.model, self.data, self.cfg
        mujoco.mj_resetData(m, d)
        target_xy, self.hit_index = start.sample_start(self, options)
        self._set_hit_site()
        d.mocap_pos[self.target_mocap] = [target_xy[0], target_xy[1], cfg["target_half_size"]]

        start.place_in_grasp(self)  # the arm at the setting's start pose, the tool in the closed grasp
        self._steps = 0
        self._no_grip_steps = 0
        self._terminated = False  # set by a terminating step; step() then asks for reset()
        self.tool_keypoints_local = kp.choose_tool_keypoints(self)
        obs = self._get_obs()
        self._env_state = obs["keypoints"][:2].reshape(-1).copy()  # first-frame hit and target pixels
        obs["environment_state"] = self._env_state.copy()
        return obs, self._info(success=False, dropped=False, wrong_contact=False)

    def _set_hit_site(self) -> None:
        """Move the model's one hitting-point site (and its sensor) to the sampled boundary point."""
        self.model.site_pos[self.hit_site] = hit_point_local(self.spec_tool, self.hit_index)
        self.model.site_sameframe[self.hit_site] = 0  # the position above is used, not the body's origin

    @property
    def hit_pitch(self) -> float:
        """Strike pitch (radians, about the finger axis) of the designated hitting point."""
        return float(self.hit_table[self.hit_index, 2])

    def step(self, action):
        if self._terminated:
            raise RuntimeError("ToolHit: the episode has terminated (a strike, a drop or a wrong-part contact); "
                               "call reset() before step()")
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (7,):
            raise ValueError(f"action must have shape (7,), got {action.shape}")
        if not np.all(np.isfinite(action)):
            raise ValueError(f"action contains NaN or inf: {action.tolist()}; the policy output is invalid")
        action = np.clip(action, -1.0, 1.0)  # learned policies overshoot (robosuite clips too)
        self._apply_action(action)

        m, d, cfg = self.model, self.data, self.cfg
        n_chunks = cfg["substep_checks"]
        chunk = self._n_substeps // n_chunks
        success = wrong_contact = False
        hit_site = self.hit_site
        for _ in range(n_chunks):
            z_before = d.site_xpos[hit_site][2]
            mujoco.mj_step(m, d, chunk)
            down_speed = (z_before - d.site_xpos[hit_site][2]) / (chunk * m.opt.timestep)
            s, w = self.judge(d, d.site_xpos[hit_site], down_speed, d.xmat[self.tool_body].reshape(3, 3),
                              d.mocap_pos[self.target_mocap][:2])
            success |= s
            wrong_contact |= w
            if success or (wrong_contact and self.judge.wrong_part_ends_episode):
                break
        # positions, Jacobians and contacts of the state the next action sees (mj_step leaves them one
        # physics step old)
        mujoco.mj_forward(m, d)
        self._steps += 1
        gripped = self._tool_touches_fingers()
        self._no_grip_steps = 0 if gripped else self._no_grip_steps + 1
        tool_pos = d.xpos[self.tool_body]
        dropped = bool(
            self._no_grip_steps >= cfg["drop_steps"]
            or np.linalg.norm(tool_pos - d.site_xpos[self.grip_site]) > 0.5
        )
        obs = self._get_obs()
        if success:
            dropped = False  # struck while held, this very step
        failed = dropped or (wrong_contact and self.judge.wrong_part_ends_episode)
        terminated = bool(success or failed)
        self._terminated = terminated
        limit = self._max_episode_steps
        truncated = bool(limit is not None and self._steps >= limit and not terminated)
        return obs, float(success), terminated, truncated, self._info(success, dropped, wrong_contact)

    def render(self):
        """The camera at (visualization_height, visualization_width) with the designated hitting point (blue
        ring), the target (red ring) and, after set_plan(), a keypoint plan drawn: what lerobot-eval's
        videos show. Observations are rendered separately, at the observation size, with nothing drawn."""
        return visualization_frame(self) if self.render_mode == "rgb_array" else None

    def set_plan(self, plan: np.ndarray | None, points: list[int] | None = None) -> None:
        """A keypoint plan (H, K, 2) in observation pixels for render() to draw (None clears it); `points`:
        which of the 7 keypoints its K tracks are (all 7 by default; the 5 tool points for the atm variant)."""
        self._plan = None if plan is None else np.asarray(plan, dtype=np.float32).reshape(-1, len(points or
                                                                                                  range(N_KEYPOINTS)), 2)
        self._plan_points = points

    def close(self):
        if getattr(self, "_camera", None) is not None:
            self._camera.close()

    # ------------------------------------------------------------------ control
    def _apply_action(self, action: np.ndarray) -> None:
        d, cfg = self.data, self.cfg  # the OSC_POSE delta tracked by one damped-least-squares IK step
        d.ctrl[:7] = kin.dls_joint_targets(
            self.model, d, self.grip_site, self.arm_qadr, self.arm_dofadr, self.arm_range,
            action[:3] * cfg["action_scale"]["pos"], action[3:6] * cfg["action_scale"]["rot"], self._start_q,
            cfg["ik_damping"], cfg["ik_nullspace_gain"])
        # gripper: +1 closes (finger target 0 m), -1 opens (0.04 m per finger)
        d.ctrl[7:9] = 0.04 * (1.0 - action[6]) / 2.0

    # ------------------------------------------------------------------ contacts
    def _tool_touches_fingers(self) -> bool:
        return self.judge.pads_touching(self.data) > 0

    # ------------------------------------------------------------------ keypoints (keypoints.py)
    def keypoints_world(self) -> np.ndarray:
        """(7, 3) metres: hitting point, target point (cube top centre), 5 tool keypoints."""
        return kp.keypoints_world(self)

    def _keypoints(self) -> tuple[np.ndarray, np.ndarray]:
        return kp.project_keypoints(self)

    # ------------------------------------------------------------------ observation
    def _agent_pos(self) -> np.ndarray:
        d = self.data
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, d.site_xmat[self.grip_site])
        return np.concatenate(
            [d.qpos[self.arm_qadr], d.qvel[self.arm_dofadr], d.site_xpos[self.grip_site], quat, d.qpos[self.finger_qadr]]
        ).astype(np.float32)

    def _get_obs(self) -> dict[str, Any]:
        px, vis = self._keypoints()
        obs: dict[str, Any] = {"agent_pos": self._agent_pos(), "keypoints": px, "keypoints_visible": vis,
                               "environment_state": self._env_state.copy()}
        if "pixels" in self.obs_type:
            self._last_frame = self._render_rgb()
            obs["pixels"] = {"agentview": self._last_frame}
        return obs

    def _info(self, success: bool, dropped: bool, wrong_contact: bool) -> dict[str, Any]:
        return {
            "is_success": bool(success),
            "tool_dropped": bool(dropped),
            "wrong_part_contact": bool(wrong_contact),
            "hit_index": self.hit_index,
            "hit_point_local": hit_point_local(self.spec_tool, self.hit_index),
            "strike_pitch": self.hit_pitch,
            "target_pos": self.data.mocap_pos[self.target_mocap].copy(),
            "tool": self.tool,
            "setting": self.setting,
        }

    # ------------------------------------------------------------------ rendering
    def _render_rgb(self) -> np.ndarray:
        return self._camera.rgb(self.data)

    def _render_buffer(self, kind: str) -> np.ndarray:
        """The camera's `kind` ('segmentation' or 'depth') buffer of the current state."""
        return self._camera.buffer(self.data, kind)

    def tool_mask(self) -> np.ndarray:
        """(H, W) bool: the camera's pixels that see the tool, from a segmentation render."""
        seg = self._render_buffer("segmentation")
        return (seg[..., 1] == mujoco.mjtObj.mjOBJ_GEOM) & np.isin(seg[..., 0], self.tool_geoms)

    def render_depth(self) -> np.ndarray:
        """(H, W) metres along the camera's optical axis."""
        return self._render_buffer("depth")

    # ------------------------------------------------------------------ helpers for planners, scripts and tests
    def strike_rotation(self, pitch: float | None = None) -> np.ndarray:
        """World rotation (3, 3) of the grip site that turns the tool, about its axis across the grip,
        to `pitch` (radians; default: the designated hitting point's strike pitch), from the tool's
        actual pose (so a tool that slipped in the fingers is still brought to its strike pitch)."""
        pitch = self.hit_pitch if pitch is None else float(pitch)
        d = self.data
        return kin.strike_rotation(d.site_xmat[self.grip_site].reshape(3, 3).copy(),
                                   d.xmat[self.tool_body].reshape(3, 3), pitch)

    def hit_point_world(self) -> np.ndarray:
        return self.data.site_xpos[self.hit_site].copy()

    def target_top_world(self) -> np.ndarray:
        """The target point: the cube's top-face centre, metres."""
        return self.data.mocap_pos[self.target_mocap] + np.array([0.0, 0.0, self.cfg["target_half_size"]])

    # ------------------------------------------------------------------ pickling (state.py)
    def __getstate__(self):
        return snapshot(self)

    def __setstate__(self, state):
        self.__init__(**state["kwargs"])
        restore(self, state)
