"""How a ToolHit episode starts: the three settings' start poses (solved once per env by IK), the
target and hitting point drawn at reset (or given in reset's options), and the tool placed in the
closed grasp. Functions of a `ToolHitEnv`; the env calls them from __init__ and reset()."""

from __future__ import annotations

import mujoco
import numpy as np

from .hitpoints import sample_hit
from .kinematics import FLIP, rot_y, rot_z, solve_ik

ARM_HOME = np.array([0.0, 0.2, 0.0, -2.2, 0.0, 0.85, 0.785])  # IK seed, radians

# The three initial configurations of every tool (docs/env.md): where the hand starts, which way the
# tool points (heading of its long axis about world z) and how it is held (grasp pitch of the tool
# between the fingers, about the finger axis).
SETTING_POSES = {
    1: {"grip_xy": (0.50, -0.10), "heading_deg": 90.0, "grasp_pitch_deg": 0.0},
    2: {"grip_xy": (0.46, 0.12), "heading_deg": -90.0, "grasp_pitch_deg": 15.0},
    3: {"grip_xy": (0.56, -0.02), "heading_deg": 60.0, "grasp_pitch_deg": -15.0},
}


def start_configuration(env) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """The setting's arm start posture (7,) radians, and the tool's pose in the grip-site frame (offset
    (3,) m, rotation (3, 3)): hand vertical over the setting's grip point, the tool's lowest point
    `start_clearance` above the table. Deterministic."""
    pose = SETTING_POSES[env.setting]
    heading = np.deg2rad(pose["heading_deg"])
    r_site = rot_z(heading) @ FLIP  # hand vertical, fingers across the tool
    # tool in the grip-site frame: mirrored axes, then pitched about the finger axis
    r_tool_in_site = FLIP @ rot_y(np.deg2rad(pose["grasp_pitch_deg"]))
    pts = env.spec_tool.surface_samples() @ r_tool_in_site.T  # in the site frame, z down
    depth = float(pts[:, 2].max())  # how far the tool reaches below the grip site
    goal_pos = np.array([*pose["grip_xy"], depth + env.cfg["start_clearance"]])
    q = solve_ik(env.model, env.grip_site, env.arm_qadr, env.arm_dofadr, env.arm_range, goal_pos, r_site,
                 ARM_HOME.copy(), goal_name=f"the start pose of setting {env.setting}")
    return q, (np.zeros(3), r_tool_in_site)


def sample_start(env, options: dict | None) -> tuple[np.ndarray, int]:
    """The episode's target cube centre (x, y) m and hitting point (a row of env.hit_table): drawn from
    env.np_random (x, y, then the hitting point), then replaced by options' "target_xy" / "hit_index"."""
    region = env.cfg["target_region"]
    target_xy = np.array([env.np_random.uniform(*region["x"]), env.np_random.uniform(*region["y"])])
    hit_index = sample_hit(env.spec_tool, env.np_random)
    options = options or {}
    if "hit_index" in options:
        hit_index = check_hit_index(env, options["hit_index"])
    if "target_xy" in options:
        target_xy = check_target_xy(env, options["target_xy"])
    return target_xy, hit_index


def check_hit_index(env, value) -> int:
    n = len(env.hit_table)
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 0 <= int(value) < n:
        raise ValueError(f"options['hit_index']={value!r}: give an int in [0, {n}), a row of "
                         f"gym_toolhit.hitpoints.boundary_table for the {env.tool}")
    return int(value)


def check_target_xy(env, value) -> np.ndarray:
    xy = np.asarray(value, dtype=float)
    region = env.cfg["target_region"]
    if xy.shape != (2,) or not np.all(np.isfinite(xy)) or not (
        region["x"][0] <= xy[0] <= region["x"][1] and region["y"][0] <= xy[1] <= region["y"][1]
    ):
        raise ValueError(f"options['target_xy']={np.asarray(value).tolist()}: give finite (x, y) metres with "
                         f"x in {list(region['x'])} and y in {list(region['y'])} (the target region)")
    return xy


def place_in_grasp(env) -> None:
    """Arm at its start posture, the tool in the hand with the fingers closing on its grasp region,
    then 0.1 s of physics for the grasp to settle."""
    m, d = env.model, env.data
    d.qpos[env.arm_qadr] = env._start_q
    d.ctrl[:7] = env._start_q
    mujoco.mj_kinematics(m, d)
    site_pos, site_rot = d.site_xpos[env.grip_site].copy(), d.site_xmat[env.grip_site].reshape(3, 3)
    offset, r_tool_in_site = env._tool_in_site
    tool_rot = site_rot @ r_tool_in_site
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, tool_rot.ravel())
    d.qpos[env.tool_qadr : env.tool_qadr + 3] = site_pos + site_rot @ offset
    d.qpos[env.tool_qadr + 3 : env.tool_qadr + 7] = quat
    half_w = env.spec_tool.grip_half_width
    d.qpos[env.finger_qadr] = half_w  # pads touching the grasp region
    d.ctrl[7:9] = 0.0  # closing: each finger squeezes with its 70 N limit
    mujoco.mj_forward(m, d)
    mujoco.mj_step(m, d, 50)  # 0.1 s for the grasp to settle
