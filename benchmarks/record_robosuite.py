"""Recordings that do not come from ToolHit's renderer, with exact ground truth, for benchmarks/tracking_offscene.py.

    # robosuite 1.5.2 needs mujoco <= 3.9.0, so it gets its own venv (not the project's):
    python3.12 -m venv /tmp/rsvenv && /tmp/rsvenv/bin/pip install robosuite==1.5.2 "mujoco<=3.9.0" h5py
    MUJOCO_GL=egl /tmp/rsvenv/bin/python benchmarks/record_robosuite.py --out /tmp/offscene [--demos 4] [--size 128]

robosuite's Lift scene (Panda, its own meshes, materials and lights, robosuite's operational-space
controller) with a scripted arm: the closed gripper wanders to random waypoints (turning about its axis on
the way), then comes down behind the cube and strikes it. Per camera (agentview, sideview, frontview) one
file `robosuite_<camera>.hdf5` in robomimic's layout, the images as robosuite stores them (OpenGL
convention: bottom row first; `env_args` type 1, so `forge-convert-real --flip-vertical auto` flips
them), and `robosuite_<camera>.truth.npz` with the ground truth in the upright image:
- per demo `<demo>/depth` (T, H, W) metres, `<demo>/body` (H, W) body id seen at each pixel of frame 0,
  `<demo>/xpos` (T, nbody, 3) and `<demo>/xmat` (T, nbody, 3, 3) body poses, `<demo>/hit` and
  `<demo>/target` the annotated pixels (a finger tip of the gripper, the top of the cube), as a person
  would click them (pixel centres);
- `cam_pos`, `cam_mat`, `focal_px`, `tool_bodies` (the last link, hand and fingers, rigid while the gripper
  stays closed: the "tool" here).
Any first-frame pixel's true track follows from these (unproject with depth, fix it on its body, move
it with the body, project); visible where the projected depth matches the rendered depth.
"""

# ruff: noqa: B023, N806  (T: the episode length; the closures in the recording loop are called within the iteration that defines them)

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402


def project(p_world: np.ndarray, cam_pos, cam_mat, f: float, h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) world -> (N, 2) pixels (x right, y down, pixel centres at .5) and depth along the view axis"""
    pc = (p_world - cam_pos) @ cam_mat  # camera frame: x right, y up, looking down -z
    d = -pc[:, 2]
    return np.stack([w / 2 + f * pc[:, 0] / d, h / 2 - f * pc[:, 1] / d], axis=1), d


def main() -> None:
    import h5py
    import mujoco

    try:
        import robosuite as suite
    except ImportError:
        raise SystemExit("record_robosuite.py: robosuite is not installed in this Python; it needs mujoco <= 3.9.0, so "
                         "give it its own venv: python3.12 -m venv /tmp/rsvenv && /tmp/rsvenv/bin/pip install "
                         "robosuite==1.5.2 'mujoco<=3.9.0' h5py, then run this with /tmp/rsvenv/bin/python") from None

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--demos", type=int, default=4, help="per camera")
    p.add_argument("--size", type=int, default=128)
    p.add_argument("--cameras", default="agentview,sideview,frontview")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    size = a.size
    for ci, cam in enumerate(a.cameras.split(",")):
        env = suite.make("Lift", robots="Panda", has_renderer=False, has_offscreen_renderer=False,
                         use_camera_obs=False, control_freq=20, horizon=1000, hard_reset=False,
                         seed=a.seed + 1000 * ci)  # robosuite draws the cube placement from it
        m = env.sim.model._model
        d = env.sim.data._data
        cam_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, cam)
        names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, i) for i in range(m.nbody)]
        # the rigid body the hitting point is on: the last link, the hand and the (closed) fingers
        tool_bodies = np.array([i for i, n in enumerate(names) if n.startswith("gripper0_") or n in ("robot0_right_hand", "robot0_link7")])
        cube = names.index("cube_main")
        tips = [names.index("gripper0_right_finger_joint1_tip"), names.index("gripper0_right_finger_joint2_tip")]
        opt = mujoco.MjvOption()
        opt.geomgroup[0] = 0  # robosuite's collision geoms (group 0) are not drawn, as in its own renders
        rgb_r = mujoco.Renderer(m, size, size)
        depth_r = mujoco.Renderer(m, size, size)
        depth_r.enable_depth_rendering()
        seg_r = mujoco.Renderer(m, size, size)
        seg_r.enable_segmentation_rendering()
        f_px = 0.5 * size / np.tan(np.deg2rad(m.cam_fovy[cam_id]) / 2)
        rng = np.random.default_rng(a.seed + 1000 * ci)
        h5 = h5py.File(a.out / f"robosuite_{cam}.hdf5.tmp", "w")
        data = h5.create_group("data")
        data.attrs["env_args"] = json.dumps({"env_name": "Lift", "type": 1, "env_kwargs": {
            "robots": ["Panda"], "control_freq": 20, "camera_names": [cam], "camera_heights": size,
            "camera_widths": size}})
        truth = {}
        for k in range(a.demos):
            obs = env.reset()
            rec = {key: [] for key in ("img", "depth", "xpos", "xmat", "joint_pos", "joint_vel", "eef_pos", "eef_quat",
                                       "gripper_qpos", "actions")}
            seg0 = None

            def grab(obs):
                nonlocal seg0
                for r in (rgb_r, depth_r, seg_r):
                    r.update_scene(d, camera=cam_id, scene_option=opt)
                rec["img"].append(rgb_r.render().copy())
                rec["depth"].append(depth_r.render().astype(np.float32))
                if seg0 is None:
                    s = seg_r.render()
                    geom = np.where(s[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), s[..., 0], -1)
                    seg0 = np.where(geom >= 0, m.geom_bodyid[np.maximum(geom, 0)], -1)
                rec["xpos"].append(d.xpos.copy())
                rec["xmat"].append(d.xmat.reshape(-1, 3, 3).copy())
                for key in ("joint_pos", "joint_vel", "eef_pos", "eef_quat", "gripper_qpos"):
                    rec[key].append(obs[f"robot0_{key}"].astype(np.float32))

            cube_pos = obs["cube_pos"].copy()
            # waypoints: 3 random ones above the table (the first reached before recording starts, so that
            # the gripper is in view on frame 0), then behind the cube at its height, then through it
            side = rng.choice([-1, 1])
            waypoints = [cube_pos + [rng.uniform(-0.15, 0.05), rng.uniform(-0.15, 0.15), rng.uniform(0.1, 0.22)]
                         for _ in range(3)]
            approach = cube_pos + [0, side * 0.09, 0.03]
            waypoints += [approach + [0, 0, 0.08], approach, cube_pos + [0, -side * 0.06, 0.03]]
            yaw = rng.uniform(-0.25, 0.25, size=len(waypoints))
            yaw[-2:] = 0.0
            for wi, wp in enumerate(waypoints):
                if wi == 1:
                    grab(obs)
                for _ in range(40):
                    err = wp - obs["robot0_eef_pos"]
                    if np.linalg.norm(err) < 0.01:
                        break
                    act = np.zeros(7)
                    act[:3] = np.clip(err / 0.05 * 1.5, -1, 1) * (0.5 if wi == len(waypoints) - 1 else 0.35)
                    act[5] = yaw[wi]
                    act[6] = 1.0  # closed
                    obs, *_ = env.step(act)
                    if wi >= 1:
                        rec["actions"].append(act.astype(np.float32))
                        grab(obs)
            rec["actions"].append(np.zeros(7, np.float32))  # the last frame's action (robomimic: one per obs)
            T = len(rec["img"])
            xpos, xmat = np.stack(rec["xpos"]), np.stack(rec["xmat"])
            cp, cm = d.cam_xpos[cam_id].copy(), d.cam_xmat[cam_id].reshape(3, 3).copy()

            def click(world_pts, bodies):
                """the visible pixel of `bodies` nearest to the projection of the first of world_pts that is seen"""
                on = np.isin(seg0, bodies)
                ys, xs = np.nonzero(on)
                best = None
                for wpt in world_pts:
                    px, _ = project(wpt[None], cp, cm, f_px, size, size)
                    dist = np.hypot(xs + 0.5 - px[0, 0], ys + 0.5 - px[0, 1])
                    j = int(np.argmin(dist))
                    if best is None or dist[j] < best[0]:
                        best = (dist[j], np.array([xs[j] + 0.5, ys[j] + 0.5]))
                return best[1]

            hit = click([xpos[0, t] for t in tips], tool_bodies)
            top = xpos[0, cube] + [0, 0, 0.02]
            target = click([top], [cube])
            g = data.create_group(f"demo_{k}")
            obs_g = g.create_group("obs")
            obs_g.create_dataset(f"{cam}_image", data=np.stack(rec["img"])[:, ::-1], compression="gzip")
            for key in ("joint_pos", "joint_vel", "eef_pos", "eef_quat", "gripper_qpos"):
                obs_g.create_dataset(f"robot0_{key}", data=np.stack(rec[key]))
            g.create_dataset("actions", data=np.stack(rec["actions"]))
            g.attrs["num_samples"] = T
            truth.update({f"demo_{k}/depth": np.stack(rec["depth"]).astype(np.float16), f"demo_{k}/body": seg0.astype(np.int16),
                          f"demo_{k}/xpos": xpos.astype(np.float32), f"demo_{k}/xmat": xmat.astype(np.float32),
                          f"demo_{k}/hit": hit, f"demo_{k}/target": target})
            print(f"{cam} demo_{k}: {T} frames, hit {hit}, target {target}")
        h5.close()
        os.replace(a.out / f"robosuite_{cam}.hdf5.tmp", a.out / f"robosuite_{cam}.hdf5")
        np.savez_compressed(a.out / f"robosuite_{cam}.truth.npz", cam_pos=cp, cam_mat=cm, focal_px=f_px,
                            tool_bodies=tool_bodies, **truth)
        for r in (rgb_r, depth_r, seg_r):
            r.close()
        env.close()


if __name__ == "__main__":
    main()
