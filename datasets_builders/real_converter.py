"""forge-convert-real's converter (the command line: `forge_datasets.convert_real`): per episode, the
tool mask, its 5 tool keypoints and the tracks of all 7 points (phase 1, cached per episode), then the
LeRobotDataset written by LeRobot's own writer (phase 2); the dataset card for the Hub."""

from __future__ import annotations

import json
import os
import shutil
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from lerobot_forge.spec import (
    KEYPOINTS_FUTURE_IS_PAD,
    OBS_ENV_STATE,
    OBS_KEYPOINTS,
    OBS_KEYPOINTS_FUTURE,
    OBS_KEYPOINTS_VISIBLE,
    OBS_STATE,
    REAL_BUILD_FORMAT,
    STATE_NAMES,
    TOOLS,
)

from .dataset_format import (
    ACTION_FEATURE,
    BUILD_META,
    ENV_STATE_FEATURE,
    check_resumable,
    future_keypoints,
    keypoint_features,
    paper_card,
    replace_dir,
    write_json_atomic,
)
from .quiet import progress_bars_off
from .real_actions import clipped_count, state_and_actions
from .real_annotations import annotation_for, annotation_key, load_annotations
from .real_io import DEFAULT_STATE_KEYS, ConvertError, RawEpisode
from .tracking import (
    DEFAULT_TRACKER,
    MIN_MASK_PIXELS,
    CoTracker,
    ModelLoadError,
    Sam2Masker,
    make_mask,
    make_tracker,
    tool_keypoints,
)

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
            "format": REAL_BUILD_FORMAT, "input": str(self.input), "input_format": fmt, "repo_id": repo_id,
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
            key = annotation_key(ann)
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
        return annotation_key(annotation_for(annotations, name, hw, base)) == key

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
                        OBS_STATE: state[t],
                        OBS_ENV_STATE: env_state,
                        OBS_KEYPOINTS: kps[t].reshape(-1),
                        OBS_KEYPOINTS_VISIBLE: cached[name]["visible"][t],
                        OBS_KEYPOINTS_FUTURE: future[t].reshape(-1),
                        KEYPOINTS_FUTURE_IS_PAD: pad[t],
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
            OBS_STATE: {"dtype": "float32", "shape": (state_dim,),
                                  "names": list(STATE_NAMES) if (tuple(self.state_keys) == DEFAULT_STATE_KEYS
                                                                 and state_dim == len(STATE_NAMES)) else None},
            OBS_ENV_STATE: ENV_STATE_FEATURE,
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
