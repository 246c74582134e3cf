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

from . import keypoints as kp
from .camera import project
from .hitpoints import boundary_table, hit_point_local, sample_hit
from .keypoints import N_KEYPOINTS, N_TOOL_KEYPOINTS
from .scene import GROUP_PANDA_COLLISION, GROUP_PANDA_VISUAL, GROUP_SCENE, build_model
from .scoring import RULES, StrikeJudge
from .tools import TOOL_SPECS, TOOLS, task_description

SETTINGS = (1, 2, 3)
AGENT_POS_DIM = 23
# the names of agent_pos's numbers (observation.state's `names` in every FORGE dataset)
STATE_NAMES = ([f"joint{i}_pos" for i in range(1, 8)] + [f"joint{i}_vel" for i in range(1, 8)]
               + ["grip_x", "grip_y", "grip_z", "grip_qw", "grip_qx", "grip_qy", "grip_qz", "finger_left", "finger_right"])
assert len(STATE_NAMES) == AGENT_POS_DIM
ENV_STATE_DIM = 4  # environment_state: first-frame hitting and target points, pixels
ARM_HOME = np.array([0.0, 0.2, 0.0, -2.2, 0.0, 0.85, 0.785])  # IK seed, radians


def default_config() -> dict[str, Any]:
    """Control, physics and task constants (units in the keys' comments)."""
    return {
        "ctrl_dt": 0.05,  # s, 20 Hz as robomimic
        "sim_dt": 0.002,  # s, MuJoCo timestep (xmls/scene.xml)
        "episode_length": 200,  # control steps (10 s)
        "action_scale": {"pos": 0.05, "rot": 0.5},  # m and rad per step at |action| = 1 (OSC_POSE output_max)
        "ik_damping": 0.05,  # damped least squares lambda
        "ik_nullspace_gain": 0.2,  # pull towards the setting's start posture in the Jacobian null space
        # m, in the tool's x-z plane: contacts this close to the designated hitting point are its part's (a
        # flat face centred on the 5 cm cube touches its top within 3.5 cm)
        "success_radius": 0.04,
        "over_cube_margin": 0.01,  # m: at a strike the hitting point is over the cube's top face, +- this
        "strike_speed": 0.05,  # m/s, the hitting point must move down at least this fast at contact
        "top_face_tolerance": 0.005,  # m, the contact must lie this close to the cube's top face
        "drop_steps": 3,  # control steps without finger contact before the tool counts as dropped
        "substep_checks": 5,  # contact checks per control step (every 5 physics steps)
        "start_clearance": 0.12,  # m, lowest tool point above the table at reset
        "target_region": {"x": (0.42, 0.62), "y": (-0.2, 0.2)},  # m, target cube centre on the table
        "target_half_size": 0.025,  # m
    }


# The three initial configurations of every tool (docs/env.md): where the hand starts, which way the
# tool points (heading of its long axis about world z) and how it is held (grasp pitch of the tool
# between the fingers, about the finger axis).
SETTING_POSES = {
    1: {"grip_xy": (0.50, -0.10), "heading_deg": 90.0, "grasp_pitch_deg": 0.0},
    2: {"grip_xy": (0.46, 0.12), "heading_deg": -90.0, "grasp_pitch_deg": 15.0},
    3: {"grip_xy": (0.56, -0.02), "heading_deg": 60.0, "grasp_pitch_deg": -15.0},
}


def _rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


_FLIP = np.diag([1.0, -1.0, -1.0])  # grip-site frame <-> tool frame (z down vs z up, y mirrored)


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
        if not isinstance(tool, str) or tool not in TOOL_SPECS:
            raise ValueError(f"unknown tool {tool!r}: choose one of {', '.join(TOOLS)}")
        if isinstance(setting, bool) or not isinstance(setting, (int, np.integer)) or setting not in SETTINGS:
            raise ValueError(f"unknown setting {setting!r}: choose one of {', '.join(map(str, SETTINGS))}")
        if obs_type not in ("pixels_agent_pos", "agent_pos"):
            raise ValueError(f"unknown obs_type {obs_type!r}: choose 'pixels_agent_pos' or 'agent_pos'")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"unknown render_mode {render_mode!r}: ToolHit renders only 'rgb_array'")
        if observation_height < 16 or observation_width < 16:
            raise ValueError("observation_height and observation_width must be >= 16 pixels")
        if visualization_height < 16 or visualization_width < 16:
            raise ValueError("visualization_height and visualization_width must be >= 16 pixels")
        self._init_kwargs = dict(
            tool=tool, setting=setting, obs_type=obs_type, observation_height=observation_height,
            observation_width=observation_width, render_mode=render_mode, visual_meshes=visual_meshes,
            max_episode_steps=max_episode_steps, success_rule=success_rule,
            visualization_height=visualization_height, visualization_width=visualization_width,
        )
        if success_rule not in RULES:
            raise ValueError(f"unknown success_rule {success_rule!r}: choose one of {', '.join(RULES)} "
                             "('strict' is the paper's scoring)")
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
        self._renderer: mujoco.Renderer | None = None
        self._vis_renderer: mujoco.Renderer | None = None
        self.judge = StrikeJudge(self._is_tool_geom, self.pad_geoms, self.target_geom, self.cfg, success_rule)
        self.hit_table = boundary_table(self.spec_tool)  # rows [x, z, strike pitch, weight], tool frame
        self._start_q, self._tool_in_site = self._start_configuration()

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

    # ------------------------------------------------------------------ start pose (IK, deterministic)
    def _start_configuration(self) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
        pose = SETTING_POSES[self.setting]
        heading = np.deg2rad(pose["heading_deg"])
        r_site = _rot_z(heading) @ _FLIP  # hand vertical, fingers across the tool
        # tool in the grip-site frame: mirrored axes, then pitched about the finger axis
        r_tool_in_site = _FLIP @ _rot_y(np.deg2rad(pose["grasp_pitch_deg"]))
        pts = self.spec_tool.surface_samples() @ r_tool_in_site.T  # in the site frame, z down
        depth = float(pts[:, 2].max())  # how far the tool reaches below the grip site
        goal_pos = np.array([*pose["grip_xy"], depth + self.cfg["start_clearance"]])
        q = self._solve_ik(goal_pos, r_site, ARM_HOME.copy())
        return q, (np.zeros(3), r_tool_in_site)

    def _solve_ik(self, pos: np.ndarray, rot: np.ndarray, q: np.ndarray, iters: int = 300) -> np.ndarray:
        m, d = self.model, mujoco.MjData(self.model)
        jac_p, jac_r = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        for _ in range(iters):
            d.qpos[self.arm_qadr] = q
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            err = np.concatenate([pos - d.site_xpos[self.grip_site], rotation_error(rot, d.site_xmat[self.grip_site])])
            if np.linalg.norm(err) < 1e-6:
                break
            mujoco.mj_jacSite(m, d, jac_p, jac_r, self.grip_site)
            j = np.vstack([jac_p, jac_r])[:, self.arm_dofadr]
            dq = j.T @ np.linalg.solve(j @ j.T + 1e-4 * np.eye(6), err)
            q = np.clip(q + dq, self.arm_range[:, 0], self.arm_range[:, 1])
        if np.linalg.norm(err) > 1e-3:
            raise RuntimeError(f"IK did not reach the start pose of setting {self.setting} (error {err})")
        return q

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        m, d, cfg = self.model, self.data, self.cfg
        mujoco.mj_resetData(m, d)
        region = cfg["target_region"]
        target_xy = np.array([self.np_random.uniform(*region["x"]), self.np_random.uniform(*region["y"])])
        self.hit_index = sample_hit(self.spec_tool, self.np_random)
        options = options or {}
        if "hit_index" in options:
            self.hit_index = self._check_hit_index(options["hit_index"])
        if "target_xy" in options:
            target_xy = self._check_target_xy(options["target_xy"])
        self._set_hit_site()
        d.mocap_pos[self.target_mocap] = [target_xy[0], target_xy[1], cfg["target_half_size"]]

        d.qpos[self.arm_qadr] = self._start_q
        d.ctrl[:7] = self._start_q
        mujoco.mj_kinematics(m, d)
        site_pos, site_rot = d.site_xpos[self.grip_site].copy(), d.site_xmat[self.grip_site].reshape(3, 3)
        offset, r_tool_in_site = self._tool_in_site
        tool_rot = site_rot @ r_tool_in_site
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, tool_rot.ravel())
        d.qpos[self.tool_qadr : self.tool_qadr + 3] = site_pos + site_rot @ offset
        d.qpos[self.tool_qadr + 3 : self.tool_qadr + 7] = quat
        half_w = self.spec_tool.grip_half_width
        d.qpos[self.finger_qadr] = half_w  # pads touching the grasp region
        d.ctrl[7:9] = 0.0  # closing: each finger squeezes with its 70 N limit
        mujoco.mj_forward(m, d)
        mujoco.mj_step(m, d, 50)  # 0.1 s for the grasp to settle
        self._steps = 0
        self._no_grip_steps = 0
        self._terminated = False  # set by a terminating step; step() then asks for reset()
        self.tool_keypoints_local = kp.choose_tool_keypoints(self)
        obs = self._get_obs()
        self._env_state = obs["keypoints"][:2].reshape(-1).copy()  # first-frame hit and target pixels
        obs["environment_state"] = self._env_state.copy()
        return obs, self._info(success=False, dropped=False, wrong_contact=False)

    def _check_hit_index(self, value) -> int:
        n = len(self.hit_table)
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 0 <= int(value) < n:
            raise ValueError(f"options['hit_index']={value!r}: give an int in [0, {n}), a row of "
                             f"gym_toolhit.hitpoints.boundary_table for the {self.tool}")
        return int(value)

    def _check_target_xy(self, value) -> np.ndarray:
        xy = np.asarray(value, dtype=float)
        region = self.cfg["target_region"]
        if xy.shape != (2,) or not np.all(np.isfinite(xy)) or not (
            region["x"][0] <= xy[0] <= region["x"][1] and region["y"][0] <= xy[1] <= region["y"][1]
        ):
            raise ValueError(f"options['target_xy']={np.asarray(value).tolist()}: give finite (x, y) metres with "
                             f"x in {list(region['x'])} and y in {list(region['y'])} (the target region)")
        return xy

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
        if self.render_mode != "rgb_array":
            return None
        from .overlay import draw_overlay, to_visualization_pixels

        if self._vis_renderer is None:
            self._vis_renderer = self._new_renderer(self.vis_height, self.vis_width)
        self._vis_renderer.update_scene(self.data, camera=self.cam_id, scene_option=self._scene_option)
        frame = self._vis_renderer.render().copy()
        pts = kp.keypoints_world(self)[:2]
        px, depth = project(self.model, self.data, self.cam_id, pts, self.vis_height, self.vis_width)
        plan = None
        if self._plan is not None:
            plan = to_visualization_pixels(self._plan, (self.height, self.width), (self.vis_height, self.vis_width))
        return draw_overlay(frame, hit=px[0] if depth[0] > 0 else None, target=px[1] if depth[1] > 0 else None,
                            plan=plan, plan_points=self._plan_points)

    def set_plan(self, plan: np.ndarray | None, points: list[int] | None = None) -> None:
        """A keypoint plan (H, K, 2) in observation pixels for render() to draw (None clears it); `points`:
        which of the 7 keypoints its K tracks are (all 7 by default; the 5 tool points for the atm variant)."""
        self._plan = None if plan is None else np.asarray(plan, dtype=np.float32).reshape(-1, len(points or
                                                                                                  range(N_KEYPOINTS)), 2)
        self._plan_points = points

    def close(self):
        for name in ("_renderer", "_vis_renderer"):
            r = getattr(self, name, None)
            if r is not None:
                r.close()
                setattr(self, name, None)

    # ------------------------------------------------------------------ control
    def _apply_action(self, action: np.ndarray) -> None:
        m, d, cfg = self.model, self.data, self.cfg
        dpos = action[:3] * cfg["action_scale"]["pos"]
        drot = action[3:6] * cfg["action_scale"]["rot"]
        jac_p, jac_r = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        mujoco.mj_jacSite(m, d, jac_p, jac_r, self.grip_site)
        j = np.vstack([jac_p, jac_r])[:, self.arm_dofadr]
        j_pinv = j.T @ np.linalg.inv(j @ j.T + cfg["ik_damping"] ** 2 * np.eye(6))  # damped least squares
        q = d.qpos[self.arm_qadr]
        dq = j_pinv @ np.concatenate([dpos, drot])
        dq += (np.eye(7) - j_pinv @ j) @ (cfg["ik_nullspace_gain"] * (self._start_q - q))
        d.ctrl[:7] = np.clip(q + dq, self.arm_range[:, 0], self.arm_range[:, 1])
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
    def _new_renderer(self, height: int, width: int) -> mujoco.Renderer:
        r = mujoco.Renderer(self.model, height, width)
        r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
        r.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        r.scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = False
        return r

    def _get_renderer(self) -> mujoco.Renderer:
        if self._renderer is None:
            self._renderer = self._new_renderer(self.height, self.width)
        return self._renderer

    def _render_rgb(self) -> np.ndarray:
        r = self._get_renderer()
        r.update_scene(self.data, camera=self.cam_id, scene_option=self._scene_option)
        return r.render().copy()

    def _render_buffer(self, kind: str) -> np.ndarray:
        """The camera's `kind` ('segmentation' or 'depth') buffer of the current state."""
        r = self._get_renderer()
        getattr(r, f"enable_{kind}_rendering")()
        try:
            r.update_scene(self.data, camera=self.cam_id, scene_option=self._scene_option)
            return r.render().copy()
        finally:
            getattr(r, f"disable_{kind}_rendering")()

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
        r_site = d.site_xmat[self.grip_site].reshape(3, 3).copy()
        r_tool = d.xmat[self.tool_body].reshape(3, 3)
        axis = r_tool[:, 1]
        strike_down = r_tool @ np.array([np.sin(pitch), 0.0, -np.cos(pitch)])  # must become world -z
        v1 = strike_down - (strike_down @ axis) * axis
        v2 = np.array([0.0, 0.0, -1.0]) - (-axis[2]) * axis
        angle = np.arctan2(axis @ np.cross(v1, v2), v1 @ v2)
        return axis_angle_matrix(axis, angle) @ r_site

    def hit_point_world(self) -> np.ndarray:
        return self.data.site_xpos[self.hit_site].copy()

    def target_top_world(self) -> np.ndarray:
        """The target point: the cube's top-face centre, metres."""
        return self.data.mocap_pos[self.target_mocap] + np.array([0.0, 0.0, self.cfg["target_half_size"]])

    # ------------------------------------------------------------------ pickling
    def __getstate__(self):
        d = self.data
        return {
            "kwargs": self._init_kwargs,
            "time": d.time, "qpos": d.qpos.copy(), "qvel": d.qvel.copy(), "act": d.act.copy(),
            "ctrl": d.ctrl.copy(), "mocap_pos": d.mocap_pos.copy(), "mocap_quat": d.mocap_quat.copy(),
            "qacc_warmstart": d.qacc_warmstart.copy(),
            "hit_index": self.hit_index, "tool_keypoints_local": self.tool_keypoints_local.copy(),
            "env_state": self._env_state.copy(),
            "steps": self._steps, "no_grip_steps": self._no_grip_steps, "terminated": self._terminated,
            "np_random": self._np_random,
        }

    def __setstate__(self, state):
        self.__init__(**state["kwargs"])
        self.hit_index = state["hit_index"]
        self._set_hit_site()
        d = self.data
        d.time = state["time"]
        for key in ("qpos", "qvel", "act", "ctrl", "mocap_pos", "mocap_quat", "qacc_warmstart"):
            getattr(d, key)[:] = state[key]
        mujoco.mj_forward(self.model, d)
        d.qacc_warmstart[:] = state["qacc_warmstart"]  # mj_forward rewrote it
        self.tool_keypoints_local = state["tool_keypoints_local"]
        self._env_state = state["env_state"]
        self._steps, self._no_grip_steps = state["steps"], state["no_grip_steps"]
        self._terminated = state.get("terminated", False)
        self._np_random = state["np_random"]


def axis_angle_matrix(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation matrix of `angle` radians about `axis` (Rodrigues)."""
    axis = axis / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def rotation_error(goal: np.ndarray, current_flat: np.ndarray) -> np.ndarray:
    """Axis-angle (world frame) rotating `current` onto `goal`."""
    err = goal @ current_flat.reshape(3, 3).T
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, err.ravel())
    vel = np.zeros(3)
    mujoco.mju_quat2Vel(vel, quat, 1.0)
    return vel
