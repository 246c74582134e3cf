"""Readers for the recording shapes `forge-convert-real` takes, all to one `RawEpisode` (its state
and ToolHit's delta actions, absolute end-effector targets converted: `real_actions`).

Every problem is a `ConvertError` whose one line names the episode and the field."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lerobot_forge.spec import OBS_KEYPOINTS, OBS_STATE

from .dataset_format import BuildError

FORMATS = ("hdf5", "folder", "lerobot")
# observation.state: these fields, concatenated (robomimic's robot0_* names without the prefix);
# on a Franka they are 7 + 7 + 3 + 4 + 2 = 23 numbers, the layout of ToolHit's agent_pos
DEFAULT_STATE_KEYS = ("joint_pos", "joint_vel", "eef_pos", "eef_quat", "gripper_qpos")
TABLE_SUFFIXES = (".npz", ".parquet", ".csv")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


class ConvertError(BuildError):
    """A problem with one episode's input or with the arguments; the message names both and the fix."""


@dataclass
class RawEpisode:
    name: str  # the key annotations use: demo_N (HDF5), the folder name, episode_NNNNNN (LeRobot)
    frames: np.ndarray  # (T, H, W, 3) uint8 RGB
    fields: dict[str, np.ndarray]  # state fields and actions, each (T, d)
    fps: float
    task: str | None = None


# ---------------------------------------------------------------------------------------- video
def read_video(path: Path, episode: str) -> np.ndarray:
    import av

    try:
        with av.open(str(path)) as c:
            frames = [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]
    except Exception as e:  # noqa: BLE001 - PyAV raises many kinds; all mean the same to the user
        raise ConvertError(f"episode {episode}: video {path} is unreadable ({type(e).__name__}: {e}); "
                           f"re-encode it (e.g. ffmpeg -i IN -c:v libx264 OUT.mp4)") from None
    if not frames:
        raise ConvertError(f"episode {episode}: video {path} has no frames")
    return np.stack(frames)


def read_image_folder(path: Path, episode: str) -> np.ndarray:
    import cv2

    files = sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise ConvertError(f"episode {episode}: image folder {path} has no {'/'.join(IMAGE_SUFFIXES)} files")
    frames = []
    for p in files:
        img = cv2.imread(str(p), cv2.IMREAD_COLOR)
        if img is None:
            raise ConvertError(f"episode {episode}: image {p} is unreadable")
        frames.append(img[..., ::-1])
    if len({f.shape for f in frames}) > 1:
        raise ConvertError(f"episode {episode}: images in {path} differ in size")
    return np.stack(frames)


# ---------------------------------------------------------------------------------------- tables
def read_table(path: Path, episode: str) -> dict[str, np.ndarray]:
    """npz: one array per field; parquet / CSV: a column per field, or `<field>_<i>` columns for a
    vector field (parquet list columns also work)."""
    try:
        if path.suffix == ".npz":
            with np.load(path, allow_pickle=False) as z:
                return {k: np.asarray(z[k]) for k in z.files}
        import pandas as pd

        df = pd.read_parquet(path) if path.suffix == ".parquet" else pd.read_csv(path)
    except Exception as e:  # noqa: BLE001
        raise ConvertError(f"episode {episode}: table {path} is unreadable ({type(e).__name__}: {e})") from None
    out: dict[str, np.ndarray] = {}
    groups: dict[str, list[tuple[int, str]]] = {}
    for col in df.columns:
        base, _, idx = str(col).rpartition("_")
        if base and idx.isdigit():
            groups.setdefault(base, []).append((int(idx), col))
        else:
            values = df[col].to_numpy()
            out[str(col)] = np.stack(values) if values.dtype == object else values
    for base, cols in groups.items():
        out[base] = np.stack([df[c].to_numpy() for _, c in sorted(cols)], axis=1)
    return out


# ---------------------------------------------------------------------------------------- readers
def _fields_2d(fields: dict, episode: str) -> dict[str, np.ndarray]:
    out = {}
    for k, v in fields.items():
        v = np.asarray(v)
        if v.dtype.kind not in "fiub":
            raise ConvertError(f"episode {episode}: field {k} is not numeric (dtype {v.dtype})")
        out[k] = v.reshape(v.shape[0], int(np.prod(v.shape[1:]))).astype(np.float64) if v.ndim else v
    return out


def list_hdf5(path: Path, camera: str, fps: float | None):
    """robomimic / robosuite: data/demo_N/{obs/<camera>_image, obs/robot0_<field>, actions}; the
    control rate from data.attrs['env_args'] (env_kwargs.control_freq) unless --fps is given."""
    import h5py  # noqa: F401  (a missing h5py is an ImportError here, not read as a damaged file below)

    try:
        return _list_hdf5(path, camera, fps)
    except BuildError:
        raise
    except (OSError, KeyError, ValueError, TypeError, RuntimeError) as e:  # h5py on a damaged file
        raise ConvertError(f"--input {path} is not a readable HDF5 file ({type(e).__name__}: "
                           f"{str(e).splitlines()[0] if str(e) else 'no detail'})") from None


def _list_hdf5(path: Path, camera: str, fps: float | None):
    import h5py

    f = h5py.File(path, "r")
    with f:
        if "data" not in f:
            raise ConvertError(f"--input {path}: no 'data' group (robomimic layout: data/demo_N/...)")
        if fps is None:
            try:
                fps = _valid_fps(json.loads(f["data"].attrs["env_args"])["env_kwargs"]["control_freq"],
                                 f"--input {path}: env_args control_freq")
            except (KeyError, TypeError, ValueError, json.JSONDecodeError):
                raise ConvertError(f"--input {path}: fps missing (no data.attrs['env_args'] with "
                                   f"env_kwargs.control_freq); pass --fps") from None
        names = sorted(f["data"].keys(), key=lambda n: (len(n), n))  # demo_2 before demo_10

    def load(name: str) -> RawEpisode:
        try:
            return _load(name)
        except BuildError:
            raise
        except (OSError, KeyError, ValueError, TypeError, RuntimeError) as e:  # h5py: a damaged chunk, filter, header
            raise ConvertError(f"episode {name}: cannot read it from {path} ({type(e).__name__}: "
                               f"{str(e).splitlines()[0] if str(e) else 'no detail'}); the HDF5 file is damaged") from None

    def _load(name: str) -> RawEpisode:
        with h5py.File(path, "r") as f:
            g = f["data"][name]
            if "obs" not in g:
                raise ConvertError(f"episode {name}: field obs missing (robomimic layout: data/{name}/obs/...)")
            obs = g["obs"]
            key = f"{camera}_image"
            if key not in obs:
                raise ConvertError(f"episode {name}: field obs/{key} missing (cameras: "
                                   f"{sorted(k[:-6] for k in obs if k.endswith('_image'))}); pass --camera")
            frames = np.asarray(obs[key][()])
            fields = {k.removeprefix("robot0_"): obs[k][()] for k in obs if not k.endswith("_image")}
            fields.update({k: g[k][()] for k in g if k != "obs" and isinstance(g[k], h5py.Dataset)})
        if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8:
            raise ConvertError(f"episode {name}: field obs/{key} is {frames.dtype} {frames.shape}, expected uint8 "
                               f"(T, H, W, 3)")
        if len(frames) < 2:
            raise ConvertError(f"episode {name}: field obs/{key} has {len(frames)} frame(s); need >= 2")
        return RawEpisode(name, frames, _fields_2d(fields, name), fps)

    return [(n, lambda n=n: load(n)) for n in names]


def list_folder(path: Path, camera: str, fps: float | None):
    """INPUT/<episode>/{<camera>.mp4 | <camera>/*.png, data.<npz|parquet|csv>}, fps from --fps,
    INPUT/info.json {"fps": N} or the table's `timestamp` field (seconds)."""
    if not path.is_dir():
        raise ConvertError(f"--input {path} is not a folder (--format folder: one sub-folder per episode)")
    info_fps = None
    if (path / "info.json").exists():
        try:
            info = json.loads((path / "info.json").read_text())
        except json.JSONDecodeError as e:
            raise ConvertError(f"{path / 'info.json'} is not valid JSON ({e})") from None
        info_fps = info.get("fps") if isinstance(info, dict) else None
        if info_fps is not None:
            info_fps = _valid_fps(info_fps, f"{path / 'info.json'}: fps")
    episodes = sorted(p for p in path.iterdir() if p.is_dir() and not p.name.startswith("."))
    if not episodes:
        raise ConvertError(f"--input {path} has no episode folders")

    def load(ep: Path) -> RawEpisode:
        name = ep.name
        if (ep / f"{camera}.mp4").exists():
            frames = read_video(ep / f"{camera}.mp4", name)
        elif (ep / camera).is_dir():
            frames = read_image_folder(ep / camera, name)
        else:
            raise ConvertError(f"episode {name}: field {camera} missing (no {camera}.mp4 or {camera}/ in {ep}); "
                               f"pass --camera")
        tables = [ep / f"data{s}" for s in TABLE_SUFFIXES if (ep / f"data{s}").exists()]
        if len(tables) != 1:
            raise ConvertError(f"episode {name}: expected one of data.npz, data.parquet, data.csv in {ep}, "
                               f"found {[t.name for t in tables] or 'none'}")
        fields = _fields_2d(read_table(tables[0], name), name)
        ep_fps = fps or info_fps
        if "timestamp" in fields:
            ts = fields["timestamp"].ravel()
            if len(ts) > 1:
                dt = np.diff(ts)
                if np.any(dt <= 0):
                    raise ConvertError(f"episode {name}: field timestamp is not increasing")
                if ep_fps is None:
                    ep_fps = _valid_fps(1.0 / float(np.median(dt)) if np.median(dt) > 0 else float("nan"),
                                        f"episode {name}: fps from field timestamp")
                elif abs(np.median(dt) * ep_fps - 1.0) > 0.1:
                    raise ConvertError(f"episode {name}: field timestamp steps {np.median(dt):.4f} s, not 1/fps "
                                       f"= {1 / ep_fps:.4f} s; fix --fps or info.json")
        if ep_fps is None:
            raise ConvertError(f"episode {name}: fps missing (no --fps, no fps in {path / 'info.json'}, no "
                               f"timestamp field); pass --fps")
        return RawEpisode(name, frames, fields, float(ep_fps))

    return [(ep.name, lambda ep=ep: load(ep)) for ep in episodes]


def episode_items(ds, ep: int):
    """The items (frames) of episode `ep` of a LeRobotDataset, in order."""
    lo, hi = int(ds.meta.episodes["dataset_from_index"][ep]), int(ds.meta.episodes["dataset_to_index"][ep])
    return (ds[i] for i in range(lo, hi))


def image_to_uint8(image) -> np.ndarray:
    """A LeRobotDataset image, (C, H, W) float in [0, 1] -> (H, W, C) uint8, as it was recorded."""
    return (image.permute(1, 2, 0).numpy() * 255.0 + 0.5).astype(np.uint8)


def list_lerobot(path: Path, camera: str, fps: float | None):
    """A LeRobotDataset (v3) at --input: observation.images.<camera>, observation.state, action."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata

    if not (path / "meta" / "info.json").exists():
        raise ConvertError(f"--input {path} is not a LeRobotDataset (no meta/info.json)")
    repo_id = f"local/{path.name}"
    meta = LeRobotDatasetMetadata(repo_id, root=path)
    key = f"observation.images.{camera}"
    if key not in meta.features:
        cams = [k.removeprefix("observation.images.") for k in meta.camera_keys]
        raise ConvertError(f"--input {path}: field {key} missing (cameras: {cams}); pass --camera")
    if OBS_KEYPOINTS in meta.features:
        raise ConvertError(f"--input {path} already has observation.keypoints; nothing to add")
    if fps is not None and abs(fps - meta.fps) > 1e-6:
        raise ConvertError(f"--fps {fps:g} disagrees with the dataset's fps {meta.fps}; leave --fps out")
    holder: dict = {}

    def load(ep: int) -> RawEpisode:
        if "ds" not in holder:
            holder["ds"] = LeRobotDataset(repo_id, root=path)
        frames, fields, task = [], {}, None
        for item in episode_items(holder["ds"], ep):
            frames.append(image_to_uint8(item[key]))
            for k in (OBS_STATE, "action"):
                if k in item:
                    fields.setdefault(k, []).append(item[k].numpy())
            task = item.get("task", task)
        return RawEpisode(f"episode_{ep:06d}", np.stack(frames), {k: np.stack(v) for k, v in fields.items()},
                          float(meta.fps), task)

    return [(f"episode_{ep:06d}", lambda ep=ep: load(ep)) for ep in range(meta.total_episodes)]


LISTERS = {"hdf5": list_hdf5, "folder": list_folder, "lerobot": list_lerobot}


def _valid_fps(value, where: str) -> float:
    """A recording rate: a finite number > 0, Hz."""
    try:
        fps = float(value)
    except (TypeError, ValueError):
        raise ConvertError(f"{where} {value!r} is not a number (frames per second)") from None
    if not (np.isfinite(fps) and fps > 0):
        raise ConvertError(f"{where} {value!r}: must be a finite number > 0 (frames per second)")
    return fps


FLIPS = ("auto", "yes", "no")


def hdf5_env_type(path: Path) -> int | None:
    """robomimic's env_args 'type' of an HDF5 recording (1: robosuite), None if it has none."""
    import h5py

    try:
        with h5py.File(path, "r") as f:
            t = json.loads(f["data"].attrs["env_args"]).get("type")
        return int(t) if t is not None else None
    except (OSError, KeyError, ValueError, TypeError, json.JSONDecodeError):
        return None


def resolve_flip(flag: str, fmt: str, path: Path) -> bool:
    """--flip-vertical: 'yes' / 'no', or 'auto': flip exactly the robosuite recordings (robomimic env_args
    "type": 1), whose camera images are stored in OpenGL's convention, bottom row first."""
    if flag not in FLIPS:
        raise ConvertError(f"--flip-vertical {flag!r}: choose one of {', '.join(FLIPS)}")
    if flag != "auto":
        return flag == "yes"
    return fmt == "hdf5" and hdf5_env_type(Path(path)) == 1


def open_input(fmt: str, path: Path, camera: str, fps: float | None, flip_vertical: bool = False):
    """-> (number of episodes, [(name, load)]): `load()` reads one episode, so a resumed run and
    the assembly read only what they need. `flip_vertical`: every frame is turned upright (rows reversed)
    as it is read, so the first-frame PNGs, the annotations, the mask, the tracks and the dataset all
    live in the upright image."""
    if fmt not in LISTERS:
        raise ConvertError(f"--format {fmt!r}: choose one of {', '.join(FORMATS)}")
    if not Path(path).exists():
        raise ConvertError(f"--input {path} does not exist")
    if fps is not None:
        fps = _valid_fps(fps, "--fps")
    episodes = LISTERS[fmt](Path(path), camera, fps)
    if flip_vertical:
        def upright(load):
            def load_upright():
                ep = load()
                ep.frames = np.ascontiguousarray(ep.frames[:, ::-1])
                return ep
            return load_upright

        episodes = [(name, upright(load)) for name, load in episodes]
    return len(episodes), episodes
