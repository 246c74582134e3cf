"""observation.state and ToolHit's delta actions of one `RawEpisode` for `forge-convert-real`, and the
conversion of absolute end-effector targets to those deltas (the inverse of ToolHit's controller)."""

from __future__ import annotations

import numpy as np

from lerobot_forge.spec import OBS_STATE

from .real_io import ConvertError, RawEpisode


def state_and_actions(ep: RawEpisode, fmt: str, state_keys, action_key: str, convention: str,
                      pos_scale: float, rot_scale: float, quat_order: str = "wxyz") -> tuple[np.ndarray, np.ndarray]:
    """observation.state (T, D) and ToolHit actions (T, 7) of one episode, lengths checked against
    the video. Quaternions (`eef_quat`, absolute targets) are read in `quat_order` and written
    (w, x, y, z), ToolHit's (MuJoCo's) order; robosuite records (x, y, z, w)."""
    t_len = len(ep.frames)
    if fmt == "lerobot":
        state_keys, action_key = (OBS_STATE,), "action"

    def field(name: str, width: int | None = None) -> np.ndarray:
        if name not in ep.fields:
            raise ConvertError(f"episode {ep.name}: field {name} missing (has {sorted(ep.fields)})")
        v = ep.fields[name]
        if len(v) != t_len:
            raise ConvertError(f"episode {ep.name}: field {name} has {len(v)} rows but the video has {t_len} frames")
        if width is not None and v.shape[1] != width:
            raise ConvertError(f"episode {ep.name}: field {name} has {v.shape[1]} columns, expected {width}")
        if not np.all(np.isfinite(v)):
            raise ConvertError(f"episode {ep.name}: field {name} contains NaN or inf")
        return v

    def wxyz(q: np.ndarray, name: str = "eef_quat") -> np.ndarray:
        norms = np.linalg.norm(q, axis=1)
        if np.any(norms < 1e-6):
            row = int(np.argmax(norms < 1e-6))
            raise ConvertError(f"episode {ep.name}: field {name} row {row} is a zero quaternion; a rotation needs a "
                               "unit quaternion (check the recording)")
        return q[:, [3, 0, 1, 2]] if quat_order == "xyzw" else q

    state = np.concatenate([wxyz(field(k, 4)) if k == "eef_quat" else field(k) for k in state_keys], axis=1)
    if convention == "delta":
        actions = field(action_key, 7)
    elif convention == "absolute":
        targets = field(action_key, 8).copy()
        targets[:, 3:7] = wxyz(targets[:, 3:7], f"{action_key} (its quaternion)")
        actions = absolute_to_delta(targets, field("eef_pos", 3), wxyz(field("eef_quat", 4)), pos_scale, rot_scale)
    else:
        raise ConvertError(f"--action-convention {convention!r}: choose delta or absolute")
    # ToolHit's action range, as the env clips what a policy sends (its statistics stay finite)
    return state.astype(np.float32), np.clip(actions, -1.0, 1.0).astype(np.float32)


def clipped_count(ep: RawEpisode, action_key: str, convention: str) -> int:
    """How many of the episode's delta action values lie outside [-1, 1] (state_and_actions clips them)."""
    if convention != "delta" or action_key not in ep.fields:
        return 0
    return int(np.sum(np.abs(np.asarray(ep.fields[action_key], dtype=np.float64)) > 1.0))


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(N, 4) quaternions (w, x, y, z) -> (N, 3, 3)"""
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], axis=1)


def matrix_to_rotvec(r: np.ndarray) -> np.ndarray:
    """(N, 3, 3) -> (N, 3) axis * angle, angle in [0, pi]"""
    cos = np.clip((np.trace(r, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arccos(cos)
    vee = np.stack([r[:, 2, 1] - r[:, 1, 2], r[:, 0, 2] - r[:, 2, 0], r[:, 1, 0] - r[:, 0, 1]], -1)
    sin = np.sin(angle)
    small = sin < 1e-6
    axis = vee / np.where(small, 1.0, 2.0 * sin)[:, None]
    out = axis * angle[:, None]
    out[small & (angle < 1.0)] = 0.5 * vee[small & (angle < 1.0)]  # near 0: first order
    for i in np.flatnonzero(small & (angle >= 1.0)):  # near pi: the axis from the symmetric part
        b = (r[i] + np.eye(3)) / 2.0
        k = int(np.argmax(np.diag(b)))
        axis_i = b[:, k] / np.sqrt(max(b[k, k], 1e-12))
        out[i] = axis_i * angle[i]
    return out


def absolute_to_delta(targets: np.ndarray, eef_pos: np.ndarray, eef_quat: np.ndarray, pos_scale: float = 0.05,
                      rot_scale: float = 0.5) -> np.ndarray:
    """Absolute end-effector targets (T, 8) = [x, y, z, qw, qx, qy, qz, g] (metres, world frame;
    g in [0, 1], 1 = closed, as DROID's gripper_position) and the measured pose at each frame ->
    ToolHit actions (T, 7): [(p* - p) / pos_scale, log(R* R^T) / rot_scale, 2 g - 1], clipped to
    [-1, 1]. This is the inverse of ToolHit's controller, which moves the grip site by
    action[:3] * 0.05 m and rotates it by action[3:6] * 0.5 rad about world axes per step."""
    dpos = (targets[:, :3] - eef_pos) / pos_scale
    r_goal, r_now = quat_to_matrix(targets[:, 3:7]), quat_to_matrix(eef_quat)
    drot = matrix_to_rotvec(r_goal @ np.transpose(r_now, (0, 2, 1))) / rot_scale
    grip = 2.0 * np.clip(targets[:, 7:8], 0.0, 1.0) - 1.0
    return np.clip(np.concatenate([dpos, drot, grip], axis=1), -1.0, 1.0)
