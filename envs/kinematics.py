"""The Panda's kinematics in ToolHit: rotations, orientation errors and damped-least-squares IK.

Functions of a MuJoCo (model, data) and the arm's indices (`site`: the grip site; `qadr`, `dofadr`:
the 7 arm joints' qpos / dof addresses; `qrange`: their (7, 2) limits, radians), so the env, the
scripted striker and the MPPI planner (`forge_datasets.mppi`) share one copy. NumPy and MuJoCo only.
"""

from __future__ import annotations

import mujoco
import numpy as np

FLIP = np.diag([1.0, -1.0, -1.0])  # grip-site frame <-> tool frame (z down vs z up, y mirrored)


def rot_z(a: float) -> np.ndarray:
    """Rotation matrix of `a` radians about z."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_y(a: float) -> np.ndarray:
    """Rotation matrix of `a` radians about y."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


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


def strike_rotation(r_site: np.ndarray, r_tool: np.ndarray, pitch: float) -> np.ndarray:
    """World rotation (3, 3) of the grip site, now at `r_site`, that turns a tool at `r_tool` about its
    axis across the grip (its y) until its direction at strike pitch `pitch` (radians) points down."""
    axis = r_tool[:, 1]
    strike_down = r_tool @ np.array([np.sin(pitch), 0.0, -np.cos(pitch)])  # must become world -z
    v1 = strike_down - (strike_down @ axis) * axis
    v2 = np.array([0.0, 0.0, -1.0]) - (-axis[2]) * axis
    angle = np.arctan2(axis @ np.cross(v1, v2), v1 @ v2)
    return axis_angle_matrix(axis, angle) @ r_site


def solve_ik(model: mujoco.MjModel, site: int, qadr: np.ndarray, dofadr: np.ndarray, qrange: np.ndarray,
             pos: np.ndarray, rot: np.ndarray, q: np.ndarray, iters: int = 300,
             goal_name: str = "the goal pose") -> np.ndarray:
    """Arm joint angles (7,) that put the site at world `pos` (3,) with rotation `rot` (3, 3), by damped
    least squares from `q`, in a scratch MjData (the caller's state is not touched). RuntimeError if
    it stays over 1e-3 away (`goal_name` names the goal in the message)."""
    d = mujoco.MjData(model)
    jac_p, jac_r = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    for _ in range(iters):
        d.qpos[qadr] = q
        mujoco.mj_kinematics(model, d)
        mujoco.mj_comPos(model, d)
        err = np.concatenate([pos - d.site_xpos[site], rotation_error(rot, d.site_xmat[site])])
        if np.linalg.norm(err) < 1e-6:
            break
        mujoco.mj_jacSite(model, d, jac_p, jac_r, site)
        j = np.vstack([jac_p, jac_r])[:, dofadr]
        dq = j.T @ np.linalg.solve(j @ j.T + 1e-4 * np.eye(6), err)
        q = np.clip(q + dq, qrange[:, 0], qrange[:, 1])
    if np.linalg.norm(err) > 1e-3:
        raise RuntimeError(f"IK did not reach {goal_name} (error {err})")
    return q


def dls_joint_targets(model: mujoco.MjModel, data: mujoco.MjData, site: int, qadr: np.ndarray, dofadr: np.ndarray,
                      qrange: np.ndarray, dpos: np.ndarray, drot: np.ndarray, q_rest: np.ndarray,
                      damping: float, nullspace_gain: float) -> np.ndarray:
    """Joint targets (7,) that move the site by `dpos` (m) and `drot` (axis-angle, rad, world frame) from
    the state in `data`: one damped-least-squares step, with a pull towards `q_rest` in the Jacobian's
    null space, clipped to the joint limits (how ToolHit tracks an OSC_POSE action)."""
    jac_p, jac_r = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, data, jac_p, jac_r, site)
    j = np.vstack([jac_p, jac_r])[:, dofadr]
    j_pinv = j.T @ np.linalg.inv(j @ j.T + damping ** 2 * np.eye(6))  # damped least squares
    q = data.qpos[qadr]
    dq = j_pinv @ np.concatenate([dpos, drot])
    dq += (np.eye(len(qadr)) - j_pinv @ j) @ (nullspace_gain * (q_rest - q))
    return np.clip(q + dq, qrange[:, 0], qrange[:, 1])
