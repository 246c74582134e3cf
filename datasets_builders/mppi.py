"""Four-stage MPPI demonstration generator for ToolHit-v0 (FORGE, Appx. A.2, Tab. 6).

MPPI optimises the translational command [dx, dy, dz] of ToolHit's action; the rotational command
comes from servo control towards the tool turned to the hitting point's strike pitch (from stage 2
on, once the tool is lifted); the gripper stays closed. Sampled command sequences are rolled out in MuJoCo
itself, in parallel threads (`mujoco.rollout`), and scored with the paper's stage rewards, written
below as data (stage -> term -> weight, sharpness, clip) to be read side by side with Tab. 6.

Recorded actions are exactly the actions passed to `ToolHitEnv.step`, so replaying them from the
episode's seed reproduces the episode.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np
from mujoco import rollout

from gym_toolhit import ToolHitEnv
from gym_toolhit.kinematics import rotation_error


@dataclass(frozen=True)
class Term:
    """One reward term: weight * exp(-sharpness * q) (shaping) or weight * min(q, clip) (progress/value)."""

    quantity: str
    weight: float
    sharpness: float | None = None
    clip: float | None = None

    def __call__(self, q: np.ndarray) -> np.ndarray:
        if self.sharpness is not None:
            return self.weight * np.exp(-self.sharpness * q)
        return self.weight * np.minimum(q, self.clip)


# Tab. 6 of the paper. Quantities (metres): d_x, d_y, d_xy: hitting point to target along x, y and in
# the xy plane; delta_*: their step-wise reductions; z_lift: lift of the hitting point above its
# initial height; delta_z_lift: step-wise lift; e_z: error to the hover height; neg_delta_z_head: the
# hitting point's downward motion in the step. z_1 = `MPPIConfig.lift_height`.
REWARDS: dict[int, dict[str, Term]] = {
    1: {  # lift the tool and align it with the target along x and y
        "r_lift": Term("z_lift", 18.0, clip=None),  # clip = z_1, filled in from the config
        "r_lift_prog": Term("delta_z_lift", 100.0, clip=0.02),
        "r_x": Term("d_x", 22.0, sharpness=18.0),
        "r_x_prog": Term("delta_d_x", 120.0, clip=0.02),
        "r_y": Term("d_y", 8.0, sharpness=8.0),
        "r_y_prog": Term("delta_d_y", 35.0, clip=0.02),
    },
    2: {  # move the tool toward the target while keeping the hover height
        "r_xy": Term("d_xy", 14.0, sharpness=10.0),
        "r_x": Term("d_x", 12.0, sharpness=18.0),
        "r_y": Term("d_y", 8.0, sharpness=10.0),
        "r_z": Term("e_z", 7.0, sharpness=18.0),
        "r_xy_prog": Term("delta_d_xy", 95.0, clip=0.02),
        "r_x_prog": Term("delta_d_x", 80.0, clip=0.02),
        "r_y_prog": Term("delta_d_y", 40.0, clip=0.02),
    },
    3: {  # finely align the hitting point above the target
        "r_xy": Term("d_xy", 14.0, sharpness=14.0),
        "r_x": Term("d_x", 14.0, sharpness=24.0),
        "r_y": Term("d_y", 10.0, sharpness=18.0),
        "r_xy_prog": Term("delta_d_xy", 145.0, clip=0.018),
        "r_x_prog": Term("delta_d_x", 135.0, clip=0.018),
        "r_y_prog": Term("delta_d_y", 110.0, clip=0.018),
        "r_z": Term("e_z", 7.0, sharpness=18.0),
    },
    4: {  # keep the hitting point over the target and strike downward
        "r_xy": Term("d_xy", 12.0, sharpness=16.0),
        "r_x": Term("d_x", 14.0, sharpness=28.0),
        "r_y": Term("d_y", 10.0, sharpness=18.0),
        "r_xy_prog": Term("delta_d_xy", 120.0, clip=0.015),
        "r_x_prog": Term("delta_d_x", 100.0, clip=0.015),
        "r_y_prog": Term("delta_d_y", 80.0, clip=0.015),
        "r_hit": Term("neg_delta_z_head", 150.0, clip=0.05),
    },
}
CONTACT_REWARD = 150.0  # r_contact, on valid downward contact (all stages)

# Not in Tab. 6 (which lists the *main* terms): the hover-height shaping r_z alone is too flat far from
# the hover height to hold it against the xy terms' sampling noise, so stages 2-3 also reward progress
# towards it, in the same min(delta, clip) form as the table's progress terms.
ADDED_REWARDS: dict[int, dict[str, Term]] = {
    2: {"r_z_prog": Term("delta_e_z", 60.0, clip=0.02)},
    3: {"r_z_prog": Term("delta_e_z", 60.0, clip=0.018)},
}


@dataclass
class MPPIConfig:
    samples: int = 32  # rollouts per planning step (the nominal sequence is one of them)
    horizon: int = 6  # control steps per rollout (0.3 s)
    temperature: float = 0.1  # lambda, relative to the spread of the sampled returns
    noise: float = 0.35  # std of the translational command perturbation, action units
    discount: float = 0.95
    lift_height: float = 0.05  # z_1, m
    hover_height: float = 0.06  # m of the hitting point above the target's top face in stages 2-3
    stage2_lift: float = 0.04  # m of lift after which stage 1 hands over to stage 2
    stage3_xy: float = 0.03  # m; stage 2 -> 3 when d_xy and e_z are below these
    stage3_z: float = 0.02
    stage4_xy: float = 0.008  # m; stage 3 -> 4 (strike) when d_xy is below this
    back_to_3_xy: float = 0.025  # m; stage 4 falls back to 3 if the point drifts this far
    rot_gain: float = 0.25  # servo: fraction of the orientation error commanded per step (gentle: a fast
    # swing shakes light tools out of the fingers)
    max_steps: int = 200  # control steps before the attempt counts as a failure (ToolHit's episode length)
    nthread: int = 2
    stages: dict = field(default_factory=lambda: REWARDS)


class MPPIPlanner:
    """Plans one episode in a ToolHitEnv. Call `reset_episode()` after `env.reset`, then `act()`."""

    def __init__(self, env: ToolHitEnv, cfg: MPPIConfig | None = None, seed: int = 0):
        self.env, self.cfg = env, cfg or MPPIConfig()
        self.rng = np.random.default_rng(seed)
        m = env.model
        self._datas = [mujoco.MjData(m) for _ in range(self.cfg.nthread)]
        self._pool = rollout.Rollout(nthread=self.cfg.nthread)
        self._state_spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self._sub = env._n_substeps
        self.stages = {k: {**v, **ADDED_REWARDS.get(k, {})} for k, v in self.cfg.stages.items()}
        self.stages[1]["r_lift"] = Term("z_lift", REWARDS[1]["r_lift"].weight, clip=self.cfg.lift_height)

    def close(self) -> None:
        self._pool.close()

    def reset_episode(self) -> None:
        env, d = self.env, self.env.data
        self.stage = 1
        self.nominal = np.zeros((self.cfg.horizon, 3))
        self.z0 = env.hit_point_world()[2]
        for dd in self._datas:
            dd.mocap_pos[:] = d.mocap_pos
            dd.mocap_quat[:] = d.mocap_quat

    def snapshot(self) -> dict:
        """The planner's state mid-episode (stage, warm-start sequence, random generator): with the env's
        own (gym_toolhit.state.snapshot), what continuing the episode exactly needs."""
        return {"stage": self.stage, "nominal": self.nominal.copy(), "z0": self.z0,
                "rng": self.rng.bit_generator.state}

    def restore(self, state: dict, rng: np.random.Generator | None = None) -> None:
        """Put a `snapshot` back; `rng` replaces its random generator (another draw of the same planner)."""
        self.stage, self.nominal, self.z0 = state["stage"], state["nominal"].copy(), state["z0"]
        if rng is None:
            rng = np.random.default_rng()
            rng.bit_generator.state = state["rng"]
        self.rng = rng

    # ----------------------------------------------------------------- quantities and rewards
    def _quantities(self, hit: np.ndarray, prev: np.ndarray) -> dict[str, np.ndarray]:
        """hit, prev: (..., 3) hitting point now and one control step before."""
        t = self.env.target_top_world()
        hover = t[2] + self.cfg.hover_height

        def dists(p):
            dx, dy = np.abs(p[..., 0] - t[0]), np.abs(p[..., 1] - t[1])
            return dx, dy, np.hypot(dx, dy)

        dx, dy, dxy = dists(hit)
        pdx, pdy, pdxy = dists(prev)
        return {
            "d_x": dx, "d_y": dy, "d_xy": dxy,
            "delta_d_x": pdx - dx, "delta_d_y": pdy - dy, "delta_d_xy": pdxy - dxy,
            "z_lift": hit[..., 2] - self.z0, "delta_z_lift": hit[..., 2] - prev[..., 2],
            "e_z": np.abs(hit[..., 2] - hover), "neg_delta_z_head": prev[..., 2] - hit[..., 2],
            "delta_e_z": np.abs(prev[..., 2] - hover) - np.abs(hit[..., 2] - hover),
            "contact": (dxy <= 0.015) & (hit[..., 2] <= t[2] + 0.004)
            & (prev[..., 2] - hit[..., 2] > 0.0),
        }

    def reward(self, stage: int, hit: np.ndarray, prev: np.ndarray) -> np.ndarray:
        q = self._quantities(hit, prev)
        r = sum(term(q[term.quantity]) for term in self.stages[stage].values())
        return r + CONTACT_REWARD * q["contact"]

    # ----------------------------------------------------------------- stage machine
    def _update_stage(self) -> None:
        c, env = self.cfg, self.env
        hit = env.hit_point_world()
        q = self._quantities(hit, hit)
        if self.stage == 1 and q["z_lift"] >= c.stage2_lift:
            self.stage = 2
        if self.stage == 2 and q["d_xy"] < c.stage3_xy and q["e_z"] < c.stage3_z:
            self.stage = 3
        if self.stage == 3 and q["d_xy"] < c.stage4_xy:
            self.stage = 4
        elif self.stage == 4 and q["d_xy"] > c.back_to_3_xy:
            self.stage = 3

    # ----------------------------------------------------------------- planning
    def _rotation_commands(self) -> np.ndarray:
        """Servo rotation commands (horizon, 3), in action units, extrapolated over the horizon."""
        env, c = self.env, self.cfg
        scale = env.cfg["action_scale"]["rot"]
        # servo target of every stage: the tool turned to the hitting point's strike pitch, from the
        # tool's actual pose (closed loop, so a slip in the fingers is corrected)
        err = rotation_error(env.strike_rotation(), env.data.site_xmat[env.grip_site])
        out = np.zeros((c.horizon, 3))
        if self.stage == 1:
            # lift first, turn after: turning a long tool to its strike pitch at the start height can
            # swing one end onto the cube (a wrong-part contact ends the episode)
            return out
        for k in range(c.horizon):
            cmd = np.clip(c.rot_gain * err / scale, -1.0, 1.0)
            out[k] = cmd
            err = err - cmd * scale
        return out

    def act(self) -> np.ndarray:
        """The next action (7,) float32 for env.step."""
        env, c, m, d = self.env, self.cfg, self.env.model, self.env.data
        self._update_stage()
        rot_cmds = self._rotation_commands()
        noise = self.rng.normal(0.0, c.noise, size=(c.samples, c.horizon, 3))
        noise[0] = 0.0  # keep the nominal sequence among the samples
        trans = np.clip(self.nominal[None] + noise, -1.0, 1.0)

        # joint-target sequences: the env's damped-least-squares IK, linearised at the current state
        jac_p, jac_r = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        mujoco.mj_jacSite(m, d, jac_p, jac_r, env.grip_site)
        j = np.vstack([jac_p, jac_r])[:, env.arm_dofadr]
        j_pinv = j.T @ np.linalg.inv(j @ j.T + env.cfg["ik_damping"] ** 2 * np.eye(6))
        scale = env.cfg["action_scale"]
        twist = np.concatenate([trans * scale["pos"], np.broadcast_to(rot_cmds * scale["rot"], trans.shape)], axis=-1)
        q_targets = d.qpos[env.arm_qadr] + np.cumsum(twist @ j_pinv.T, axis=1)
        q_targets = np.clip(q_targets, env.arm_range[:, 0], env.arm_range[:, 1])
        ctrl = np.zeros((c.samples, c.horizon, m.nu))
        ctrl[..., :7] = q_targets
        ctrl[..., 7:] = 0.0  # gripper closed
        ctrl = np.repeat(ctrl, self._sub, axis=1)

        state0 = np.empty(mujoco.mj_stateSize(m, self._state_spec))
        mujoco.mj_getState(m, d, state0, self._state_spec)
        _, sensordata = self._pool.rollout(m, self._datas, np.tile(state0, (c.samples, 1)), ctrl,
                                           nstep=c.horizon * self._sub)
        hits = sensordata[:, self._sub - 1 :: self._sub, :3]  # the "hit_pos" sensor (samples, horizon, 3) at step ends
        prev = np.concatenate([np.broadcast_to(env.hit_point_world(), (c.samples, 1, 3)), hits[:, :-1]], axis=1)
        rewards = self.reward(self.stage, hits, prev)  # (samples, horizon)
        returns = (rewards * c.discount ** np.arange(c.horizon)).sum(axis=1)
        spread = returns.max() - returns.min()
        w = np.exp((returns - returns.max()) / (c.temperature * spread + 1e-9))
        w /= w.sum()
        self.nominal = np.einsum("s,sht->ht", w, trans)
        action = np.concatenate([self.nominal[0], rot_cmds[0], [1.0]]).astype(np.float32)
        self.nominal = np.concatenate([self.nominal[1:], self.nominal[-1:]], axis=0)  # receding horizon
        return action


def plan_episode(env: ToolHitEnv, seed: int, cfg: MPPIConfig | None = None,
                 planner: MPPIPlanner | None = None) -> dict:
    """Reset `env` with `seed`, run MPPI until success, a drop or `max_steps`; returns the record."""
    own = planner is None
    planner = planner or MPPIPlanner(env, cfg, seed=seed)
    planner.rng = np.random.default_rng(seed)
    _, info = env.reset(seed=seed)
    planner.reset_episode()
    actions, stages = [], []
    try:
        for _ in range(planner.cfg.max_steps):
            a = planner.act()
            actions.append(a)
            stages.append(planner.stage)
            _, _, terminated, truncated, info = env.step(a)
            if terminated or truncated:
                break
    finally:
        if own:
            planner.close()
    return {
        "seed": int(seed), "tool": env.tool, "setting": env.setting, "success": bool(info["is_success"]),
        "tool_dropped": bool(info["tool_dropped"]), "wrong_part_contact": bool(info["wrong_part_contact"]),
        "hit_index": int(env.hit_index), "hit_point_local": [float(x) for x in info["hit_point_local"]],
        "strike_pitch": float(env.hit_pitch),
        "target_pos": [float(x) for x in env.data.mocap_pos[env.target_mocap]],
        "actions": np.asarray(actions, dtype=np.float32).tolist(), "stages": stages,
    }
