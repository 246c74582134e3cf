"""A scripted striker: tilt the tool so the hitting point is lowest, bring it above the target,
strike down. Used by the README demo and the tests; not a learned policy and not the MPPI planner."""

from __future__ import annotations

import numpy as np

from .hitpoints import hit_point_local
from .kinematics import rotation_error
from .toolhit import ToolHitEnv


class ScriptedStriker:
    """Servo policy in ToolHit's action space. `use_hit_index` picks the boundary point (a row of
    `env.hit_table`) brought onto the target with its strike pitch, and `target_offset` shifts the
    aim on the table (world, metres), so tests and benchmarks can strike with another part of the
    tool or miss on purpose."""

    def __init__(self, env: ToolHitEnv, use_hit_index: int | None = None, target_offset=(0.0, 0.0),
                 hover: float = 0.06, strike_speed: float = 0.4):
        self.env = env
        # strike with this boundary point (default: the designated one); another one strikes with
        # the wrong part of the tool, which the env must not count
        self.use_hit_index = env.hit_index if use_hit_index is None else int(use_hit_index)
        self.local = hit_point_local(env.spec_tool, self.use_hit_index)
        self.target_offset = np.array([*target_offset, 0.0])
        self.hover, self.strike_speed = hover, strike_speed
        self.phase = "tilt"
        self.pitch = env.hit_table[self.use_hit_index, 2]

    def _aim_point(self) -> np.ndarray:
        d, body = self.env.data, self.env.tool_body
        return d.xpos[body] + d.xmat[body].reshape(3, 3) @ self.local

    def __call__(self) -> np.ndarray:
        env, d = self.env, self.env.data
        scale = env.cfg["action_scale"]
        # closed loop on the tool's own pose: a tool that slips in the fingers is still turned to its pitch
        rot_err = rotation_error(env.strike_rotation(self.pitch), d.site_xmat[env.grip_site])
        target = env.target_top_world() + self.target_offset
        point = self._aim_point()
        above = target + np.array([0.0, 0.0, self.hover])
        if self.phase == "tilt" and np.linalg.norm(rot_err) < 0.03:
            self.phase = "align"
        if self.phase == "align" and np.linalg.norm((above - point)[:2]) < 0.004 and abs(above[2] - point[2]) < 0.01:
            self.phase = "strike"
        if self.phase == "tilt":
            goal = point + np.array([0.0, 0.0, max(0.0, above[2] - point[2])]) * 0.5
        elif self.phase == "align":
            goal = above
        else:
            goal = np.array([target[0], target[1], point[2] - self.strike_speed * env.cfg["ctrl_dt"]])
        dpos = np.clip((goal - point) / scale["pos"], -1.0, 1.0)
        drot = np.clip(rot_err / scale["rot"], -1.0, 1.0)
        return np.concatenate([dpos, drot, [1.0]]).astype(np.float32)


def run_strike(env: ToolHitEnv, max_steps: int = 200, **kwargs) -> dict:
    """Roll the scripted striker out from the env's current state; returns the last info and frames."""
    policy = ScriptedStriker(env, **kwargs)
    info: dict = {}
    frames = []
    wrong_contact = False
    steps = 0
    for steps in range(1, max_steps + 1):  # noqa: B007 (the count is returned)
        obs, _, terminated, truncated, info = env.step(policy())
        wrong_contact |= info["wrong_part_contact"]
        if "pixels" in obs:
            frames.append(obs["pixels"]["agentview"])
        if terminated or truncated:
            break
    info = dict(info)
    info["steps"] = steps
    info["frames"] = frames
    info["phase"] = policy.phase
    info["any_wrong_part_contact"] = wrong_contact
    return info


def far_hit_index(env: ToolHitEnv, min_distance: float = 0.06) -> int | None:
    """A boundary point at least `min_distance` m from the designated one (the farthest such), or None:
    striking with it is striking with another part of the tool."""
    pts = env.hit_table[:, :2]
    dist = np.linalg.norm(pts - pts[env.hit_index], axis=1)
    i = int(np.argmax(dist))
    return i if dist[i] >= min_distance else None
