"""forge-convert-real: real robot recordings -> a LeRobotDataset with FORGE's keypoints.

    forge-convert-real --input demos.hdf5 --format hdf5 --first-frames frames/      # 1. PNGs to annotate
    forge-convert-real --input demos.hdf5 --format hdf5 --annotations ann.json \\
        --root data/franka_forge --repo-id USER/franka_forge                       # 2. convert

The paper's real-world data (Sec. 4.1, Appx. A.1): per episode, a person marks the hitting point and
the target point in the first frame; the tool is segmented there, 5 tool keypoints are chosen on its
mask by farthest point sampling seeded at the hitting point, and all 7 points are tracked through
the video. The output has the features forge-build-sim writes (observation.keypoints,
keypoints_visible, keypoints_future, keypoints_future_is_pad, action in ToolHit's convention), so
one `forge` policy trains on both.

Two phases, both resumable, as forge-build-sim:
1. track: each episode's keypoints are written atomically to `DIR.build/episodes/<episode>.npz` as
   soon as they are done; a rerun skips those (and redoes an episode whose annotation changed).
2. assemble: the episodes are written by LeRobot's own writer into `DIR.tmp/`, renamed to `DIR` once
   finalized: `DIR` is either absent or a complete dataset.
"""

from __future__ import annotations

import argparse
import csv
import fnmatch
import hashlib
import json
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from gym_toolhit import TOOLS
from gym_toolhit.toolhit import STATE_NAMES

from .dataset_format import (ACTION_FEATURE, BUILD_META, ENV_STATE_FEATURE, BuildError, check_resumable, future_keypoints,
                             keypoint_features, paper_card, replace_dir, write_json_atomic)
from .keypoints2d import (DEFAULT_TRACKER, MASKS, MIN_MASK_PIXELS, TRACKERS, CoTracker, ModelLoadError, Sam2Masker, make_mask,
                          make_tracker, tool_keypoints)
from .quiet import progress_bars_off, quiet
from .real_io import (DEFAULT_STATE_KEYS, FLIPS, FORMATS, ConvertError, RawEpisode, clipped_count, open_input,
                      resolve_flip, state_and_actions)

BUILD_FORMAT = 1


# ---------------------------------------------------------------------------------------- annotations
def load_annotations(path: Path) -> dict[str, dict]:
    """{episode name or glob: {hit_point, target_point, tool, pattern, [mask], [tool_points], [task]}}

    JSON: {"episodes": {"demo_0": {"hit_point": [x, y], "target_point": [x, y], "tool": "hammer",
    "pattern": 1}, "demo_*": {...}}}; CSV: columns episode, hit_x, hit_y, target_x, target_y and
    optionally tool, pattern, mask, task. Keys may be globs (`hammer_*`): an exact name wins, then
    the first glob that matches, so one line can annotate a whole tool / pattern."""
    path = Path(path)
    if not path.exists():
        raise ConvertError(f"--annotations {path} does not exist; write one (docs/real_data.md) or make the "
                           f"first-frame PNGs with --first-frames DIR")
    if path.suffix == ".csv":
        with path.open(newline="") as f:
            rows = list(csv.DictReader(f))
        need = {"episode", "hit_x", "hit_y", "target_x", "target_y"}
        if not rows or need - set(rows[0]):
            raise ConvertError(f"--annotations {path}: CSV needs the columns {sorted(need)}")
        out = {}
        for r in rows:
            try:
                entry = {"hit_point": [float(r["hit_x"]), float(r["hit_y"])],
                         "target_point": [float(r["target_x"]), float(r["target_y"])]}
            except ValueError:
                raise ConvertError(f"episode {r['episode']}: annotation hit_x/hit_y/target_x/target_y is not a "
                                   f"number in {path}") from None
            entry.update({k: r[k] for k in ("tool", "pattern", "mask", "task") if r.get(k)})
            out[r["episode"]] = entry
        return out
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ConvertError(f"--annotations {path} is not valid JSON ({e})") from None
    if not isinstance(data, dict) or not isinstance(data.get("episodes"), dict):
        raise ConvertError(f"--annotations {path}: expected {{\"episodes\": {{name: {{hit_point, target_point, "
                           f"tool, pattern}}}}}}")
    return data["episodes"]


def annotation_for(annotations: dict[str, dict], name: str, image_hw: tuple[int, int], base: Path) -> dict:
    """The checked annotation of one episode: points inside the first frame, tool, pattern >= 1."""
    entry = annotations.get(name)
    if entry is None:
        entry = next((v for k, v in annotations.items() if fnmatch.fnmatchcase(name, k)), None)
    if entry is None:
        raise ConvertError(f"episode {name}: no annotation (the file has {sorted(annotations)[:5]}...); add "
                           f"\"{name}\" or a glob matching it")
    h, w = image_hw
    if not isinstance(entry, dict):
        raise ConvertError(f"episode {name}: annotation {entry!r} is not an object with hit_point, target_point, tool")
    tool = entry.get("tool")
    tool = "tool" if tool is None else tool  # unnamed (the template's null): a generic name
    if not isinstance(tool, str) or not tool.strip():
        raise ConvertError(f"episode {name}: annotation tool {tool!r} is not a tool name (e.g. \"hammer\")")
    task = entry.get("task")
    if task is not None and not isinstance(task, str):
        raise ConvertError(f"episode {name}: annotation task {task!r} is not a string")
    out = {"tool": tool.strip(), "task": task}
    for key in ("hit_point", "target_point"):
        p = entry.get(key)
        if p is None:
            raise ConvertError(f"episode {name}: annotation {key} missing")
        try:
            x, y = (float(v) for v in p)
        except (TypeError, ValueError):
            raise ConvertError(f"episode {name}: annotation {key} {p!r} is not [x, y]") from None
        if not (0 <= x < w and 0 <= y < h):
            raise ConvertError(f"episode {name}: annotation {key} ({x:g}, {y:g}) is outside the {w}x{h} first "
                               f"frame (pixels, x right, y down)")
        out[key] = [x, y]
    try:
        out["pattern"] = int(entry.get("pattern", 1))
    except (TypeError, ValueError):
        raise ConvertError(f"episode {name}: annotation pattern {entry.get('pattern')!r} is not an integer") from None
    if out["pattern"] < 1:
        raise ConvertError(f"episode {name}: annotation pattern must be >= 1 (hitting patterns count from 1)")
    if entry.get("mask"):
        out["mask"] = str((base / entry["mask"]).resolve())
    tool_points = entry.get("tool_points") or []
    for p in tool_points:
        if not (len(p) == 2 and 0 <= float(p[0]) < w and 0 <= float(p[1]) < h):
            raise ConvertError(f"episode {name}: annotation tool_points entry {p!r} is not [x, y] inside the frame")
    out["tool_points"] = [[float(a), float(b)] for a, b in tool_points]
    return out


def write_first_frames(episodes, out: Path) -> list[Path]:
    """One PNG per episode: the first frame, enlarged to >= 512 px, with a labelled pixel grid, so
    the hitting and target point can be read off without a GUI; plus an annotation template."""
    import cv2

    out.mkdir(parents=True, exist_ok=True)
    written, template = [], {}
    for name, load in tqdm(episodes, desc="first frames", unit="ep"):
        frame = load().frames[0]
        h, w = frame.shape[:2]
        scale = max(1, int(np.ceil(512 / max(h, w))))
        img = cv2.resize(frame[..., ::-1], (w * scale, h * scale), interpolation=cv2.INTER_NEAREST)
        step = next(s for s in (5, 10, 20, 25, 50, 100, 200) if max(h, w) / s <= 16)
        for x in range(0, w, step):
            cv2.line(img, (x * scale, 0), (x * scale, h * scale), (255, 255, 255), 1)
            cv2.putText(img, str(x), (x * scale + 2, 12), cv2.FONT_HERSHEY_PLAIN, 0.8, (255, 255, 0), 1)
        for y in range(0, h, step):
            cv2.line(img, (0, y * scale), (w * scale, y * scale), (255, 255, 255), 1)
            cv2.putText(img, str(y), (2, y * scale + 12), cv2.FONT_HERSHEY_PLAIN, 0.8, (255, 255, 0), 1)
        p = out / f"{name}.png"
        cv2.imwrite(str(p), img)
        written.append(p)
        template[name] = {"hit_point": None, "target_point": None, "tool": None, "pattern": 1}
    (out / "annotations_template.json").write_text(json.dumps({"episodes": template}, indent=1))
    return written


DEFAULT_MASK = "auto"  # benchmarks/tracking_offscene.py, docs/real_data.md
TRACKER_NAMES = {"cotracker": "CoTracker3", "lk": "OpenCV pyramidal Lucas-Kanade with a forward-backward check",
                 "local": "OpenCV Lucas-Kanade on a grid around the tool keypoints, each keypoint moved with the grid "
                          "points near it that moved"}


# ---------------------------------------------------------------------------------------- converter
class RealConverter:
    def __init__(self, input_path, fmt, annotations, root, repo_id, camera="agentview", fps=None,
                 state_keys=DEFAULT_STATE_KEYS, action_key="actions", action_convention="delta",
                 pos_scale=0.05, rot_scale=0.5, image_size=None, mask=DEFAULT_MASK, tracker=DEFAULT_TRACKER,
                 sam2_checkpoint=None, sam2_config=None, cotracker_hub=None, robot_type="panda",
                 quat_order="auto", flip_vertical=False):
        self.input, self.fmt = Path(input_path).resolve(), fmt
        self.annotations_path = Path(annotations)
        self.root = Path(root)
        self.work = self.root.with_name(self.root.name + ".build")
        self.tmp = self.root.with_name(self.root.name + ".tmp")
        self.repo_id, self.camera, self.fps = repo_id, camera, fps
        self.state_keys, self.action_key = tuple(state_keys), action_key
        self.action_convention, self.pos_scale, self.rot_scale = action_convention, pos_scale, rot_scale
        self.image_size = tuple(image_size) if image_size else None  # (height, width) of the output
        self.mask, self.tracker = mask, tracker
        self.sam2 = (sam2_checkpoint, sam2_config)
        self.cotracker_hub = cotracker_hub
        self.robot_type = robot_type
        # robosuite / robomimic record quaternions (x, y, z, w); ToolHit and the other inputs (w, x, y, z)
        self.quat_order = ("xyzw" if fmt == "hdf5" else "wxyz") if quat_order == "auto" else quat_order
        self.manifest = {
            "format": BUILD_FORMAT, "input": str(self.input), "input_format": fmt, "repo_id": repo_id,
            "camera": camera, "fps": fps, "state_keys": list(self.state_keys), "action_key": action_key,
            "action_convention": action_convention, "pos_scale": pos_scale, "rot_scale": rot_scale,
            "image_size": list(self.image_size) if self.image_size else None, "mask": mask, "tracker": tracker,
            "robot_type": robot_type, "quat_order": self.quat_order, "flip_vertical": bool(flip_vertical),
        }
        self._masker = self._tracker = None

    # ------------------------------------------------------------------ checks
    # what only changes the assembly: the tracked keypoints (per episode and annotation) stay valid
    REUSABLE = frozenset({"repo_id", "fps", "state_keys", "action_key", "action_convention", "pos_scale", "rot_scale",
                          "image_size", "robot_type", "quat_order"})

    def check_outputs(self) -> bool:
        """True if the dataset is already complete; raises BuildError on conflicting outputs."""
        kept = any((self.work / "episodes").glob("*.npz"))
        return check_resumable(self.work, self.root, self.manifest, "conversion", "forge-convert-real", kept,
                               self.REUSABLE)

    # ------------------------------------------------------------------ phase 1: keypoints
    def _models(self):
        """(SAM2 or None, tracker), loaded once, on the first episode that needs them"""
        if self._tracker is None:
            try:
                self._masker = Sam2Masker(*self.sam2) if self.mask == "sam2" else None
                self._tracker = CoTracker(self.cotracker_hub) if self.tracker == "cotracker" else make_tracker(self.tracker)
            except ModelLoadError as e:
                raise ConvertError(str(e)) from None
        return self._masker, self._tracker

    def _cache(self, name: str) -> Path:
        return self.work / "episodes" / f"{name}.npz"

    def episode_keypoints(self, ep: RawEpisode, ann: dict) -> dict:
        """tool mask -> 5 tool keypoints -> tracks of all 7, on the episode's own frames."""
        import cv2

        masker, tracker = self._models()
        frames = ep.frames
        hit, target = np.array(ann["hit_point"]), np.array(ann["target_point"])
        if "mask" in ann:
            m = cv2.imread(ann["mask"], cv2.IMREAD_GRAYSCALE)
            if m is None:
                raise ConvertError(f"episode {ep.name}: annotation mask {ann['mask']} is unreadable")
            if m.shape != frames.shape[1:3]:
                raise ConvertError(f"episode {ep.name}: annotation mask is {m.shape[1]}x{m.shape[0]}, the video "
                                   f"{frames.shape[2]}x{frames.shape[1]}")
            mask, source = m > 127, "annotation"
        elif masker is not None:
            mask, source = masker(frames[0], hit, target), "sam2"
        else:
            mask, source = make_mask(self.mask, frames, hit, target, np.array(ann["tool_points"]).reshape(-1, 2))
        if mask.sum() < MIN_MASK_PIXELS:
            raise ConvertError(f"episode {ep.name}: the tool mask has {int(mask.sum())} pixels; check hit_point, "
                               f"add tool_points (more clicks on the tool) or a mask file to its annotation")
        points = np.vstack([hit, target, tool_keypoints(mask, hit)]).astype(np.float32)
        tracks, visible = tracker.track(frames, points, mask)
        return {"keypoints": tracks.astype(np.float32), "visible": visible.astype(np.float32),
                "mask": np.packbits(mask), "mask_shape": np.array(mask.shape), "mask_source": source}

    def track(self, episodes) -> None:
        self.work.mkdir(parents=True, exist_ok=True)
        (self.work / "episodes").mkdir(exist_ok=True)
        mp = self.work / "manifest.json"
        try:
            old = json.loads(mp.read_text()) if mp.exists() else {}
        except json.JSONDecodeError:
            old = {}  # check_outputs let it pass: nothing was kept
        if old != {**self.manifest, "complete": old.get("complete")} or not old:
            write_json_atomic(mp, {**self.manifest, "complete": False})
        for stale in (self.work / "episodes").glob("*.tmp*"):
            stale.unlink()  # an episode killed while being written
        annotations = load_annotations(self.annotations_path)
        base = self.annotations_path.resolve().parent
        done, first = 0, None
        bar = tqdm(episodes, desc="keypoints", unit="ep")
        for name, load in bar:
            cache = self._cache(name)
            if self._cached(cache, annotations, name, base):
                continue  # tracked by an earlier run with this annotation; assemble re-reads and re-checks it
            ep = load()
            if len(ep.frames) < 2:
                raise ConvertError(f"episode {name}: field {self.camera} has {len(ep.frames)} frame(s); need >= 2")
            ann = annotation_for(annotations, name, ep.frames.shape[1:3], base)
            # validate everything now, not after an hour of tracking
            state, _ = state_and_actions(ep, self.fmt, self.state_keys, self.action_key, self.action_convention,
                                         self.pos_scale, self.rot_scale, self.quat_order)
            first = first or {"fps": ep.fps, "state_dim": state.shape[1], "image_hw": ep.frames.shape[1:3], "first": name}
            self._check_consistent(first, name, ep, state, ep.frames if self.image_size is None else None)
            key = _annotation_key(ann)
            out = self.episode_keypoints(ep, ann)
            tmp = cache.with_name(cache.name + f".tmp{os.getpid()}.npz")
            np.savez(tmp, annotation_key=key, annotation=json.dumps(ann), **out)
            os.replace(tmp, cache)
            done += 1
            bar.set_postfix(tracked=done)
        bar.close()

    @staticmethod
    def _cached(cache: Path, annotations: dict, name: str, base: Path) -> bool:
        """True if `cache` holds this episode's keypoints for its current annotation (checked against
        the first frame's size stored with them, so the video need not be decoded again)."""
        if not cache.exists():
            return False
        try:
            with np.load(cache) as z:
                key, hw = str(z["annotation_key"]), tuple(int(v) for v in z["mask_shape"])
        except (OSError, KeyError, ValueError):
            return False  # unreadable: redo it
        return _annotation_key(annotation_for(annotations, name, hw, base)) == key

    # ------------------------------------------------------------------ phase 2: assemble
    def assemble(self, episodes) -> None:
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        if self.tmp.exists():
            shutil.rmtree(self.tmp)  # a killed assembly: redo it from the cached keypoints
        cached = {}
        for name, _ in episodes:
            with np.load(self._cache(name)) as z:
                cached[name] = {"keypoints": z["keypoints"], "visible": z["visible"],
                                "annotation": json.loads(str(z["annotation"])),
                                "mask_source": str(z["mask_source"]) if "mask_source" in z.files else None}
        names = {c["annotation"]["tool"] for c in cached.values()}
        # ToolHit's tools keep their sim index, so a merge with a forge-build-sim dataset agrees
        tools = list(TOOLS) + sorted(names - set(TOOLS))
        ds = meta = None
        n_clipped = n_actions = 0
        try:
            for name, load in tqdm(episodes, desc="write", unit="ep"):
                ep = load()
                n_clipped += clipped_count(ep, "action" if self.fmt == "lerobot" else self.action_key,
                                           self.action_convention)
                n_actions += 7 * len(ep.frames)
                state, actions = state_and_actions(ep, self.fmt, self.state_keys, self.action_key,
                                                   self.action_convention, self.pos_scale, self.rot_scale,
                                                   self.quat_order)
                frames, kps = ep.frames, cached[name]["keypoints"].copy()
                if len(kps) != len(frames):
                    raise ConvertError(f"episode {name}: the recording has {len(frames)} frames but {len(kps)} were "
                                       f"tracked (it changed since); delete {self._cache(name)} and rerun")
                if self.image_size is not None:
                    frames, kps = _resize(frames, kps, self.image_size)
                if ds is None:
                    ds = LeRobotDataset.create(repo_id=self.repo_id, fps=round(ep.fps), root=self.tmp,
                                               robot_type=self.robot_type, use_videos=True,
                                               features=self.features(frames.shape[1:3], state.shape[1]))
                    meta = {"fps": ep.fps, "state_dim": state.shape[1], "image_hw": frames.shape[1:3], "first": name}
                self._check_consistent(meta, name, ep, state, frames)  # checked in phase 1 already
                ann = cached[name]["annotation"]
                future, pad = future_keypoints(kps)
                task = ann.get("task") or ep.task or f"Strike the target point with the hitting point of the {ann['tool']}."
                env_state = kps[0, :2].reshape(-1).astype(np.float32)  # the annotated first-frame hit and target
                for t in range(len(frames)):
                    ds.add_frame({
                        f"observation.images.{self.camera}": frames[t],
                        "observation.state": state[t],
                        "observation.environment_state": env_state,
                        "observation.keypoints": kps[t].reshape(-1),
                        "observation.keypoints_visible": cached[name]["visible"][t],
                        "observation.keypoints_future": future[t].reshape(-1),
                        "keypoints_future_is_pad": pad[t],
                        "action": actions[t],
                        "tool_index": np.array([tools.index(ann["tool"])]),
                        "setting": np.array([ann["pattern"]]),
                        "task": task,
                    })
                with progress_bars_off():  # LeRobot's switch for the per-episode datasets bar
                    ds.save_episode()
        finally:
            if ds is not None:
                ds.finalize()
        lines = [{"episode_index": i, "source_episode": n, **cached[n]["annotation"],
                  "length": len(cached[n]["keypoints"]), "mask_source": cached[n]["mask_source"],
                  "visible_fraction": float(cached[n]["visible"].mean())} for i, (n, _) in enumerate(episodes)]
        (self.tmp / "meta" / "forge_real_episodes.jsonl").write_text("".join(json.dumps(x) + "\n" for x in lines))
        (self.tmp / "meta" / "forge_real.json").write_text(json.dumps({
            "tools": tools, "tool_index": "index into tools (ToolHit's 7 first, as in forge-build-sim)", "setting": "hitting pattern (annotation 'pattern')",
            **{k: v for k, v in self.manifest.items() if k != "format"},
        }, indent=1))
        if n_clipped:
            print(f"forge-convert-real: clipped {n_clipped} of {n_actions} action values to [-1, 1], ToolHit's action "
                  "range (the env clips a policy's actions the same way)", file=sys.stderr)
        write_json_atomic(self.tmp / "meta" / BUILD_META, {**self.manifest, "command": "forge-convert-real"})
        replace_dir(self.tmp, self.root)
        write_json_atomic(self.work / "manifest.json", {**self.manifest, "complete": True})

    def features(self, image_hw, state_dim: int) -> dict:
        return {
            f"observation.images.{self.camera}": {"dtype": "video", "shape": (*image_hw, 3),
                                                  "names": ["height", "width", "channels"]},
            # the default keys are ToolHit's 23-D layout: the same names, so sim and real builds merge
            "observation.state": {"dtype": "float32", "shape": (state_dim,),
                                  "names": STATE_NAMES if (tuple(self.state_keys) == DEFAULT_STATE_KEYS
                                                           and state_dim == len(STATE_NAMES)) else None},
            "observation.environment_state": ENV_STATE_FEATURE,
            **keypoint_features(),
            "action": ACTION_FEATURE,
            "tool_index": {"dtype": "int64", "shape": (1,), "names": None},  # index into meta/forge_real.json tools
            "setting": {"dtype": "int64", "shape": (1,), "names": None},  # hitting pattern, from 1
        }

    @staticmethod
    def _check_consistent(meta, name, ep, state, frames) -> None:
        if abs(ep.fps - meta["fps"]) > 1e-6:
            raise ConvertError(f"episode {name}: fps {ep.fps:g} differs from episode {meta['first']}'s {meta['fps']:g}; "
                               f"one dataset has one fps")
        if state.shape[1] != meta["state_dim"]:
            raise ConvertError(f"episode {name}: observation.state has {state.shape[1]} numbers, episode "
                               f"{meta['first']} {meta['state_dim']}")
        if frames is not None and frames.shape[1:3] != meta["image_hw"]:
            raise ConvertError(f"episode {name}: frames are {frames.shape[2]}x{frames.shape[1]}, episode "
                               f"{meta['first']}'s {meta['image_hw'][1]}x{meta['image_hw'][0]}; pass --image-size")

    # ------------------------------------------------------------------ hub
    def push_to_hub(self, private: bool = False) -> None:
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        ds = LeRobotDataset(self.repo_id, root=self.root)
        ds.push_to_hub(tags=["forge", "tool-use", "keypoints", "franka", "real-robot"], license="apache-2.0",
                       private=private, **dataset_card_kwargs(self))


def _annotation_key(ann: dict) -> str:
    return hashlib.sha256(json.dumps(ann, sort_keys=True).encode()).hexdigest()[:16]


def _resize(frames: np.ndarray, kps: np.ndarray, hw: tuple[int, int]):
    """frames to (h, w) and the keypoints with them (pixel edges map to pixel edges)"""
    import cv2

    h0, w0 = frames.shape[1:3]
    out = np.stack([cv2.resize(f, (hw[1], hw[0]), interpolation=cv2.INTER_AREA) for f in frames])
    return out, (kps * np.array([hw[1] / w0, hw[0] / h0], np.float32)).astype(np.float32)


def dataset_card_kwargs(conv: RealConverter) -> dict:
    info = json.loads((conv.root / "meta" / "forge_real.json").read_text())
    description = (
        "Real robot tool-use demonstrations with FORGE keypoints (Functional Reasoning and Grounded Execution), "
        "converted by `forge-convert-real` (package lerobot_policy_forge) from "
        f"{conv.fmt} recordings. Tools: {', '.join(info['tools'])}.\n\n"
        "Per episode the hitting point and the target point were annotated in the first frame; the tool mask "
        f"({conv.mask}) gave 5 tool keypoints by farthest point sampling seeded at the hitting point, and all 7 "
        f"points were tracked through the video ({TRACKER_NAMES[conv.tracker]}).\n\n"
        f"Features: `observation.images.{conv.camera}` (video), `observation.state`, "
        "`observation.environment_state` (4): the annotated first-frame hitting and target points, `observation.keypoints` "
        "(14) pixels [hitting point, target point, 5 tool keypoints] x (x, y), `observation.keypoints_visible`, "
        "`observation.keypoints_future` (112: 8 steps) with `keypoints_future_is_pad`, `action` (7): end-effector delta "
        "position (/ 0.05 m), delta rotation (axis-angle, / 0.5 rad) and gripper in [-1, 1] (+1 closes), the "
        "convention of the ToolHit-v0 simulation benchmark; `tool_index` (into meta/forge_real.json tools) and "
        "`setting` (the hitting pattern)."
    )
    return {"dataset_description": description, **paper_card()}


def _image_size(text: str | None):
    if not text:
        return None
    try:
        parts = [int(x) for x in text.lower().replace("x", ",").split(",")]
    except ValueError:
        raise ConvertError(f"--image-size {text!r}: give N or H,W in pixels") from None
    hw = parts * 2 if len(parts) == 1 else parts
    if len(hw) != 2 or min(hw) < 16:
        raise ConvertError(f"--image-size {text!r}: give N or H,W, each >= 16 pixels")
    return tuple(hw)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="forge-convert-real", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--input", type=Path, required=True, help="HDF5 file, episode folder, or LeRobotDataset root")
    p.add_argument("--format", choices=FORMATS, required=True)
    p.add_argument("--annotations", type=Path, help="JSON or CSV of first-frame hitting / target points")
    p.add_argument("--root", type=Path, help="output dataset folder (must not exist, or be this conversion's)")
    p.add_argument("--repo-id", help="USER/NAME of the output dataset")
    p.add_argument("--camera", default="agentview", help="camera name: <camera>_image (HDF5), <camera>.mp4 (folder), "
                                                         "observation.images.<camera> (LeRobot)")
    p.add_argument("--fps", type=float, help="recording rate, Hz (else from the input's metadata or timestamps)")
    p.add_argument("--first-frames", type=Path, metavar="DIR",
                   help="only write a first-frame PNG per episode with a pixel grid, and an annotation template")
    p.add_argument("--state-keys", default=",".join(DEFAULT_STATE_KEYS),
                   help="fields concatenated into observation.state (HDF5 also finds robot0_<field>)")
    p.add_argument("--action-key", default="actions", help="the actions field")
    p.add_argument("--action-convention", choices=("delta", "absolute"), default="delta",
                   help="delta: already ToolHit's [dpos/0.05 m, drot/0.5 rad, gripper +-1]; absolute: rows "
                        "[x, y, z, quaternion (--quat-order), gripper 0..1] converted with the measured eef_pos / "
                        "eef_quat (docs/real_data.md)")
    p.add_argument("--quat-order", choices=("auto", "wxyz", "xyzw"), default="auto",
                   help="order of eef_quat and absolute targets; auto: xyzw for hdf5 (robosuite), else wxyz")
    p.add_argument("--pos-scale", type=float, default=0.05, help="absolute -> delta: metres per unit action")
    p.add_argument("--rot-scale", type=float, default=0.5, help="absolute -> delta: radians per unit action")
    p.add_argument("--image-size", help="resize the output video to N (square) or H,W pixels; keypoints follow")
    p.add_argument("--mask", choices=(*MASKS, "sam2"), default=DEFAULT_MASK,
                   help="tool mask of the first frame: grabcut from the clicks; motion: what moves rigidly with the "
                        "hitting point through the video, seeding GrabCut; auto: grabcut unless most of its mask never "
                        "moves, then motion; sam2 (optional model)")
    p.add_argument("--sam2-checkpoint", help="--mask sam2: local checkpoint file")
    p.add_argument("--sam2-config", help="--mask sam2: model config name, e.g. configs/sam2.1/sam2.1_hiera_s.yaml")
    p.add_argument("--tracker", choices=(*TRACKERS, "cotracker"), default=DEFAULT_TRACKER,
                   help="lk: OpenCV Lucas-Kanade with forward-backward and rigid-motion checks; local: every tool "
                        "keypoint carried by the grid points around it that moved (docs/real_data.md); cotracker: CoTracker3 (CC BY-NC 4.0, non-commercial)")
    p.add_argument("--cotracker-hub", help="--tracker cotracker: local clone of facebookresearch/co-tracker")
    p.add_argument("--robot-type", default="panda", help="the dataset's robot_type; 'panda' (the Franka Emika Panda) "
                                                        "as forge-build-sim, so the two merge")
    p.add_argument("--push-to-hub", action="store_true", help="upload the finished dataset with a dataset card")
    p.add_argument("--private", action="store_true", help="with --push-to-hub: a private repository")
    p.add_argument("--flip-vertical", default="auto", choices=list(FLIPS),
                   help="turn the frames upright: auto = yes for robosuite HDF5 (env_args type 1, images stored "
                        "bottom row first), no otherwise")
    p.add_argument("--verbose", action="store_true", help="the libraries' own logs too (SVT-AV1, torchcodec, datasets)")
    args = p.parse_args(argv)
    quiet(args.verbose)
    try:
        flip = resolve_flip(args.flip_vertical, args.format, args.input)
        if flip and args.flip_vertical == "auto":
            print("robosuite recording (env_args type 1, OpenGL image convention): frames turned upright "
                  "(--flip-vertical no keeps them as stored)")
        n, episodes = open_input(args.format, args.input, args.camera, args.fps, flip_vertical=flip)
        if args.first_frames:
            written = write_first_frames(episodes, args.first_frames)
            print(f"wrote {len(written)} first-frame PNGs and annotations_template.json to {args.first_frames}")
            return
        for flag in ("annotations", "root", "repo_id"):
            if getattr(args, flag) is None:
                raise ConvertError(f"--{flag.replace('_', '-')} is required (or --first-frames DIR to make the PNGs)")
        if "/" not in args.repo_id:
            raise ConvertError(f"--repo-id {args.repo_id!r}: use the form USER/NAME")
        if args.mask == "sam2" and not (args.sam2_checkpoint and args.sam2_config):
            raise ConvertError("--mask sam2 needs --sam2-checkpoint FILE and --sam2-config NAME (no downloads)")
        if args.tracker == "cotracker" and not args.cotracker_hub:
            raise ConvertError("--tracker cotracker needs --cotracker-hub DIR (a local co-tracker clone)")
        conv = RealConverter(args.input, args.format, args.annotations, args.root, args.repo_id, args.camera, args.fps,
                             [k for k in args.state_keys.split(",") if k], args.action_key, args.action_convention,
                             args.pos_scale, args.rot_scale, _image_size(args.image_size), args.mask, args.tracker,
                             args.sam2_checkpoint, args.sam2_config, args.cotracker_hub, args.robot_type,
                             args.quat_order, flip_vertical=flip)
        start = time.perf_counter()
        if conv.check_outputs():
            print(f"{conv.root} is already complete")
        else:
            conv.track(episodes)
            conv.assemble(episodes)
            print(f"converted {n} episodes in {time.perf_counter() - start:.0f} s")
        if args.push_to_hub:
            conv.push_to_hub(private=args.private)
        print(f"dataset: {conv.root} (LeRobotDataset('{conv.repo_id}', root='{conv.root}'))")
    except BuildError as e:  # ConvertError, and the resume checks shared with forge-build-sim
        print(f"forge-convert-real: error: {e}", file=sys.stderr)
        raise SystemExit(2) from None


if __name__ == "__main__":
    main()
