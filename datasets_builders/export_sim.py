"""Render ToolHit-v0 episodes into the three recording shapes `forge-convert-real` reads, with the
simulator's ground truth kept apart: the test bed of the converter and its tracker.

    python -m forge_datasets.export_sim --format hdf5 --out DIR --tools hammer,book --episodes 2

A real lab's recordings have no keypoints: these files hold only what a Franka rig records (camera
video, joint and end-effector state, gripper, actions, timestamps) plus an annotation file with the
hitting and target point in the first frame, as a person would click them. The ground truth the
converter never sees (the env's keypoint tracks, their visibility, the tool mask of the first frame)
is returned, and written to `DIR.groundtruth.npz` by the command line.

Episodes are scripted strikes (gym_toolhit.scripted), which are fast and deterministic; what matters
here is real rendered video of a real tool motion, not the quality of the demonstration.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from gym_toolhit import ToolHitEnv
from gym_toolhit.camera import focal_px
from gym_toolhit.hitpoints import nearest_hit
from gym_toolhit.scripted import ScriptedStriker
from lerobot_forge.spec import ACTION_NAMES, AGENT_POS_DIM, OBS_IMAGE, OBS_STATE, STATE_NAMES, TOOLS

from .real_io import FORMATS

TABLES = ("npz", "parquet", "csv")
# ToolHit's agent_pos, split into the robomimic observation names (robot0_<name> in HDF5)
STATE_FIELDS = {"joint_pos": (0, 7), "joint_vel": (7, 14), "eef_pos": (14, 17), "eef_quat": (17, 21),
                "gripper_qpos": (21, 23)}


def rigid_point_tracks(pixels0: np.ndarray, depth: np.ndarray, camera: dict, body_pos: np.ndarray, body_mat: np.ndarray,
                       body: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The true tracks of first-frame pixels (N, 2) of a static pinhole camera (MuJoCo's: x right, y up,
    looking down -z; camera = {focal_px, pos, mat}): each unprojected with the first frame's depth (T, H, W)
    (metres along the view axis), fixed on its rigid body `body` (N,) (an index into body_pos (T, B, 3) and
    body_mat (T, B, 3, 3), the bodies' poses per frame), moved with it and projected. -> tracks (T, N, 2)
    pixels and visible (T, N): inside the image and not occluded by more than 1 cm (the rendered depth)."""
    _, h, w = depth.shape
    f, cam_pos, cam_mat = float(camera["focal_px"]), np.asarray(camera["pos"]), np.asarray(camera["mat"])
    pix = np.asarray(pixels0, np.float64)
    z = depth[0, np.floor(pix[:, 1]).astype(int), np.floor(pix[:, 0]).astype(int)].astype(np.float64)
    world0 = cam_pos + np.stack([(pix[:, 0] - w / 2) / f * z, -(pix[:, 1] - h / 2) / f * z, -z], axis=1) @ cam_mat.T
    local = np.einsum("nji,nj->ni", body_mat[0, body], world0 - body_pos[0, body])
    c = (body_pos[:, body] + np.einsum("tnij,nj->tni", body_mat[:, body], local) - cam_pos) @ cam_mat
    d = -c[..., 2]
    tracks = np.stack([w / 2 + f * c[..., 0] / d, h / 2 - f * c[..., 1] / d], axis=-1)
    inside = (tracks[..., 0] >= 0) & (tracks[..., 0] < w) & (tracks[..., 1] >= 0) & (tracks[..., 1] < h)
    r = np.clip(np.floor(tracks[..., 1]).astype(int), 0, h - 1)
    q = np.clip(np.floor(tracks[..., 0]).astype(int), 0, w - 1)
    visible = inside & (d <= depth[np.arange(len(depth))[:, None], r, q] + 0.01)
    return tracks.astype(np.float32), visible


@dataclass
class SimEpisode:
    name: str
    tool: str
    setting: int
    seed: int
    frames: np.ndarray  # (T, H, W, 3) uint8, the observation before each action
    agent_pos: np.ndarray  # (T, 23)
    actions: np.ndarray  # (T, 7), ToolHit's delta convention
    keypoints: np.ndarray  # (T, 7, 2) pixels: the ground truth the converter must recover
    visible: np.ndarray  # (T, 7)
    tool_mask: np.ndarray  # (H, W) bool, first frame, from the segmentation render
    depth: np.ndarray  # (T, H, W) metres along the optical axis, per frame (occlusion tests)
    tool_pose: np.ndarray  # (T, 4, 4) the tool body's pose in the world, per frame
    camera: dict  # focal_px, pos (3,), mat (3, 3): the fixed agentview camera
    fps: int = 20

    def ground_truth_tracks(self, pixels0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Where first-frame pixels (N, 2) on the tool really go: unprojected with the first frame's
        depth, fixed on the tool body, moved with it and projected. -> tracks (T, N, 2), visible
        (T, N) (not occluded by 1 cm and inside the image), on_tool (N,) (pixels off the tool mask
        have no tool motion and are flagged False)."""
        pix = np.asarray(pixels0, np.float64)
        on_tool = self.tool_mask[np.floor(pix[:, 1]).astype(int), np.floor(pix[:, 0]).astype(int)]
        poses = np.stack(self.tool_pose)
        tracks, visible = rigid_point_tracks(pix, np.stack(self.depth), self.camera, poses[:, None, :3, 3],
                                             poses[:, None, :3, :3], np.zeros(len(pix), int))
        return tracks, visible, on_tool

    def state(self, name: str) -> np.ndarray:
        a, b = STATE_FIELDS[name]
        return self.agent_pos[:, a:b]

    def absolute_actions(self, pos_scale: float = 0.05, rot_scale: float = 0.5) -> np.ndarray:
        """The same commands as absolute end-effector targets (T, 8): position, quaternion (w, x, y, z)
        and gripper in [0, 1] (1 = closed): target = current pose moved by the delta, which is what
        forge-convert-real's `--action-convention absolute` inverts."""
        out = np.zeros((len(self.actions), 8))
        for t, a in enumerate(self.actions.astype(np.float64)):
            pos = self.state("eef_pos")[t].astype(np.float64)
            quat = self.state("eef_quat")[t].astype(np.float64)
            dq = np.zeros(4)
            mujoco.mju_axisAngle2Quat(dq, a[3:6] / max(np.linalg.norm(a[3:6]), 1e-12), np.linalg.norm(a[3:6]) * rot_scale)
            target_q = np.zeros(4)
            mujoco.mju_mulQuat(target_q, dq, quat)  # world-frame rotation applied on the left
            out[t] = [*(pos + pos_scale * a[:3]), *target_q, (a[6] + 1.0) / 2.0]
        return out


def tracking_errors(ep: SimEpisode, keypoints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel errors of converted keypoints (T, 7, 2) of `ep` against the ground truth, over the
    frames where the point is really visible: the hitting and target point against the env's own
    keypoints (they were annotated from them), the 5 tool keypoints, which the converter chose
    itself, against the true motion of those first-frame pixels (points off the true tool mask,
    e.g. on a finger, are left out). -> (flat array of errors, on_tool (5,) bool)."""
    errs = [np.linalg.norm(keypoints[:, :2] - ep.keypoints[:, :2], axis=-1)[ep.visible[:, :2] > 0]]
    gt, visible, on_tool = ep.ground_truth_tracks(keypoints[0, 2:])
    err = np.linalg.norm(keypoints[:, 2:] - gt, axis=-1)
    errs.append(err[visible & on_tool[None]])
    return np.concatenate(errs), on_tool


def record_episodes(tools, settings=(1,), episodes: int = 1, image_size: int = 128, seed0: int = 0,
                    max_steps: int = 120, hit_near: dict | None = None) -> list[SimEpisode]:
    """Scripted ToolHit episodes with the camera on, `episodes` per tool and setting. `hit_near`
    {tool: (x, z)}: strike with the boundary point nearest to that tool-frame point instead of the
    seed's draw."""
    out = []
    for tool in tools:
        for setting in settings:
            env = ToolHitEnv(tool=tool, setting=setting, observation_height=image_size, observation_width=image_size)
            for k in range(episodes):
                seed = seed0 + 1000 * setting + k
                options = None
                if hit_near and tool in hit_near:
                    options = {"hit_index": nearest_hit(env.spec_tool, *hit_near[tool])}
                obs, _ = env.reset(seed=seed, options=options)
                mask = env.tool_mask()
                d, cam = env.data, env.cam_id
                camera = {"focal_px": focal_px(env.model, cam, image_size), "pos": d.cam_xpos[cam].copy(),
                          "mat": d.cam_xmat[cam].reshape(3, 3).copy()}
                policy = ScriptedStriker(env)
                rec = {"frames": [], "agent_pos": [], "actions": [], "keypoints": [], "visible": [], "depth": [],
                       "tool_pose": []}
                for _ in range(max_steps):
                    action = policy()
                    rec["depth"].append(env.render_depth())
                    pose = np.eye(4)
                    pose[:3, :3], pose[:3, 3] = d.xmat[env.tool_body].reshape(3, 3), d.xpos[env.tool_body]
                    rec["tool_pose"].append(pose)
                    rec["frames"].append(obs["pixels"]["agentview"])
                    rec["agent_pos"].append(obs["agent_pos"])
                    rec["keypoints"].append(obs["keypoints"])
                    rec["visible"].append(obs["keypoints_visible"])
                    rec["actions"].append(action)
                    obs, _, terminated, _, _ = env.step(action)
                    if terminated:
                        break
                out.append(SimEpisode(name=f"{tool}_s{setting}_{k:03d}", tool=tool, setting=setting, seed=seed,
                                      tool_mask=mask, camera=camera, fps=env.metadata["render_fps"],
                                      **{key: np.stack(v) for key, v in rec.items()}))
            env.close()
    return out


def annotations(episodes: list[SimEpisode], tool_clicks: int = 0) -> dict:
    """The annotation file a person would write: first-frame hitting and target point, whole pixels;
    with `tool_clicks`, that many more clicks on the tool (`tool_points`, GrabCut seeds), taken from
    the env's own tool keypoints (farthest from the hitting point first)."""
    out = {}
    for e in episodes:
        out[e.name] = {"hit_point": np.round(e.keypoints[0, 0]).tolist(),
                       "target_point": np.round(e.keypoints[0, 1]).tolist(), "tool": e.tool, "pattern": e.setting}
        if tool_clicks:
            out[e.name]["tool_points"] = np.round(e.keypoints[0, 2 : 2 + tool_clicks]).tolist()
    return {"episodes": out}


def write_video(path: Path, frames: np.ndarray, fps: int) -> None:
    import av

    with av.open(str(path), "w") as container:
        stream = container.add_stream("libx264", rate=fps)
        stream.height, stream.width = frames.shape[1:3]
        stream.pix_fmt = "yuv420p"
        # what a lab's recorder typically writes: lossy, but not starved; one thread: x264 with several writes
        # different bytes from run to run here, and the benchmarks and tests must see the same video each time
        stream.options = {"crf": "18", "threads": "1"}
        for f in frames:
            for packet in stream.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(f), format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)


def write_hdf5(path: Path, episodes: list[SimEpisode], camera: str = "agentview", with_fps: bool = True) -> None:
    """robomimic's layout: data/demo_N/{obs/<camera>_image, obs/robot0_*, actions}; the control rate in
    data.attrs['env_args'] and quaternions in (x, y, z, w) order, as robosuite writes them."""
    import h5py

    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        if with_fps:
            data.attrs["env_args"] = json.dumps({"env_name": "ToolHit-v0", "env_kwargs": {"control_freq": episodes[0].fps}})
        for i, e in enumerate(episodes):
            g = data.create_group(f"demo_{i}")
            g.attrs["num_samples"] = len(e.actions)
            g.create_dataset(f"obs/{camera}_image", data=e.frames, compression="gzip")
            xyzw = [1, 2, 3, 0]  # (w, x, y, z) -> (x, y, z, w)
            for name in STATE_FIELDS:
                g.create_dataset(f"obs/robot0_{name}", data=e.state(name)[:, xyzw] if name == "eef_quat" else e.state(name))
            g.create_dataset("actions", data=e.actions)
            absolute = e.absolute_actions()
            absolute[:, 3:7] = absolute[:, 3:7][:, xyzw]
            g.create_dataset("actions_abs", data=absolute)


def write_folder(root: Path, episodes: list[SimEpisode], camera: str = "agentview", table: str = "npz",
                 images: str = "mp4", with_fps: bool = True) -> None:
    """One folder per episode: <camera>.mp4 (or <camera>/000000.png ...) and data.<npz|parquet|csv>
    with a timestamp column; the fps in info.json."""
    root.mkdir(parents=True, exist_ok=True)
    if with_fps:
        (root / "info.json").write_text(json.dumps({"fps": episodes[0].fps}))
    for e in episodes:
        d = root / e.name
        d.mkdir()
        if images == "mp4":
            write_video(d / f"{camera}.mp4", e.frames, e.fps)
        else:
            import cv2

            (d / camera).mkdir()
            for t, f in enumerate(e.frames):
                cv2.imwrite(str(d / camera / f"{t:06d}.png"), f[..., ::-1])
        fields = {"timestamp": np.arange(len(e.actions)) / e.fps,
                  **{name: e.state(name) for name in STATE_FIELDS}, "actions": e.actions}
        write_table(d / f"data.{table}", fields)


def write_table(path: Path, fields: dict[str, np.ndarray]) -> None:
    """npz: one array per field; parquet / CSV: a column per component, `<field>_<i>`."""
    if path.suffix == ".npz":
        np.savez(path, **fields)
        return
    import pandas as pd

    cols = {}
    for name, arr in fields.items():
        arr = np.asarray(arr)
        if arr.ndim == 1:
            cols[name] = arr
        else:
            cols.update({f"{name}_{i}": arr[:, i] for i in range(arr.shape[1])})
    df = pd.DataFrame(cols)
    if path.suffix == ".parquet":
        df.to_parquet(path)
    else:
        df.to_csv(path, index=False, float_format="%.9g")


def write_lerobot(root: Path, episodes: list[SimEpisode], repo_id: str = "local/toolhit_raw", camera: str = "agentview") -> None:
    """A LeRobotDataset as a LeRobot recording script writes it: camera, state and action, no keypoints."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    h, w = episodes[0].frames.shape[1:3]
    image = f"{OBS_IMAGE.rpartition('.')[0]}.{camera}"  # observation.images.<camera>
    ds = LeRobotDataset.create(repo_id=repo_id, fps=episodes[0].fps, root=root, robot_type="panda", use_videos=True,
                               features={
                                   image: {"dtype": "video", "shape": (h, w, 3), "names": ["height", "width", "channels"]},
                                   OBS_STATE: {"dtype": "float32", "shape": (AGENT_POS_DIM,), "names": list(STATE_NAMES)},
                                   "action": {"dtype": "float32", "shape": (len(ACTION_NAMES),), "names": None},
                               })
    try:
        for e in episodes:
            for t in range(len(e.actions)):
                ds.add_frame({image: e.frames[t], OBS_STATE: e.agent_pos[t],
                              "action": e.actions[t], "task": f"strike the target with the {e.tool}"})
            ds.save_episode()
    finally:
        ds.finalize()


def export(fmt: str, out: Path, episodes: list[SimEpisode], tool_clicks: int = 0, **kwargs) -> Path:
    """Write `episodes` in `fmt` at `out`, and the annotation file next to it (`OUT.annotations.json`,
    see `annotations`); returns the annotation path."""
    out = Path(out)
    if fmt == "hdf5":
        write_hdf5(out, episodes, **kwargs)
        names = [f"demo_{i}" for i in range(len(episodes))]
    elif fmt == "folder":
        write_folder(out, episodes, **kwargs)
        names = [e.name for e in episodes]
    elif fmt == "lerobot":
        write_lerobot(out, episodes, **kwargs)
        names = [f"episode_{i:06d}" for i in range(len(episodes))]
    else:
        raise ValueError(f"unknown format {fmt!r}: choose from {FORMATS}")
    ann = annotations(episodes, tool_clicks)
    ann["episodes"] = {n: ann["episodes"][e.name] for n, e in zip(names, episodes, strict=True)}
    path = out.with_name(out.name + ".annotations.json")
    path.write_text(json.dumps(ann, indent=1))
    return path


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m forge_datasets.export_sim", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--format", choices=FORMATS, required=True)
    p.add_argument("--out", type=Path, required=True, help="HDF5 file, episode folder or LeRobotDataset root")
    p.add_argument("--tools", default="hammer,book", help="comma list of tools or 'all'")
    p.add_argument("--settings", default="1")
    p.add_argument("--episodes", type=int, default=1, help="per tool and setting")
    p.add_argument("--image-size", type=int, default=128)
    p.add_argument("--table", choices=TABLES, default="npz", help="folder format: the state/action table")
    p.add_argument("--tool-clicks", type=int, default=0, help="extra clicks on the tool in the annotations")
    args = p.parse_args(argv)
    tools = list(TOOLS) if args.tools == "all" else args.tools.split(",")
    eps = record_episodes(tools, [int(s) for s in args.settings.split(",")], args.episodes, args.image_size)
    ann = export(args.format, args.out, eps, args.tool_clicks, **({"table": args.table} if args.format == "folder" else {}))
    gt = args.out.with_name(args.out.name + ".groundtruth.npz")
    np.savez_compressed(gt, names=np.array([e.name for e in eps]),
                        **{f"{e.name}/{k}": getattr(e, k) for e in eps for k in ("keypoints", "visible", "tool_mask", "depth",
                                                                                  "tool_pose")})
    print(f"wrote {args.out} ({len(eps)} episodes), annotations {ann}, ground truth {gt}")


if __name__ == "__main__":
    main()
