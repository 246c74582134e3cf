"""The dataset format both builders write (forge-build-sim, forge-convert-real) and the helpers they
share: FORGE's feature layout, the future-keypoint windows, atomic writes and the resume rule. The
builders, the merge and the readers import from here, so no builder depends on another.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np

from gym_toolhit.toolhit import ENV_STATE_DIM, N_KEYPOINTS

from . import quiet as _quiet  # noqa: F401  (the quiet defaults: SVT-AV1's banner, torchcodec's traceback)

HORIZON = 8  # H: future keypoint frames per sample (FORGE System 2's prediction window)

BUILD_FORMAT = 2  # 2: boundary hitting points, strict scoring, flat keypoint features, split datasets
PAPER_URL = "https://chuhaozhou99.github.io/FORGE/"


class BuildError(RuntimeError):
    """A problem with the inputs or the output folders; the message says what to do."""


KEYPOINT_NAMES = ["hit", "target"] + [f"tool{i}" for i in range(N_KEYPOINTS - 2)]


def keypoint_features() -> dict:
    """FORGE's keypoint features, the same in the sim and the real-data builders. Flat vectors with
    names, as LeRobot's own datasets store state (its edit tools and viewer handle 1-D features; the
    (7, 2) / (8, 7, 2) arrays hit huggingface/lerobot#2445); the policy reshapes them. Layout:
    keypoints[2k:2k+2] = (x, y) of point k; keypoints_future[14h + 2k : 14h + 2k + 2] = point k at t+1+h."""
    xy = [f"{k}_{a}" for k in KEYPOINT_NAMES for a in "xy"]
    return {
        "observation.keypoints": {"dtype": "float32", "shape": (2 * N_KEYPOINTS,), "names": xy},
        "observation.keypoints_visible": {"dtype": "float32", "shape": (N_KEYPOINTS,), "names": KEYPOINT_NAMES},
        "observation.keypoints_future": {
            "dtype": "float32", "shape": (HORIZON * N_KEYPOINTS * 2,),
            "names": [f"t{h + 1}_{n}" for h in range(HORIZON) for n in xy],
        },
        # not an observation.* key: a training mask, never normalised or fed to a policy as state
        "keypoints_future_is_pad": {"dtype": "bool", "shape": (HORIZON,), "names": [f"t{h + 1}" for h in range(HORIZON)]},
    }


ENV_STATE_FEATURE = {"dtype": "float32", "shape": (ENV_STATE_DIM,), "names": ["hit_x", "hit_y", "target_x", "target_y"]}


ACTION_FEATURE = {"dtype": "float32", "shape": (7,), "names": ["dx", "dy", "dz", "rx", "ry", "rz", "gripper"]}

def future_keypoints(keypoints: np.ndarray, horizon: int = HORIZON) -> tuple[np.ndarray, np.ndarray]:
    """keypoints (T, K, 2) -> future (T, H, K, 2) with future[t, h] = keypoints[t + 1 + h], and the pad
    mask (T, H): past the episode's end the last frame is repeated and marked as padding."""
    t_len = len(keypoints)
    idx = np.arange(t_len)[:, None] + 1 + np.arange(horizon)[None]
    return keypoints[np.minimum(idx, t_len - 1)], idx >= t_len

def write_json_atomic(path: Path, obj) -> None:
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    tmp.write_text(json.dumps(obj))
    os.replace(tmp, path)

BUILD_META = "forge_build.json"  # DIR/meta/forge_build.json: the arguments the dataset was assembled with


def check_resumable(work: Path, root: Path, manifest: dict, noun: str, command: str, kept_work: bool = True,
                    reusable: frozenset = frozenset()) -> bool:
    """The resume rule of both builders. True if `root` is already this run's dataset (a rerun is a
    no-op); False if there is work to do; BuildError if `work` holds kept work made with other
    arguments or `root` is something else.

    `kept_work`: whether `work` holds anything worth keeping (planned demos, tracked episodes); a run
    that kept nothing (e.g. it failed validation) never binds the next one. `reusable`: the manifest
    fields whose change keeps that work valid (they only change the assembled dataset): a rerun with
    other values reuses the work and rewrites `root`. A dataset records the arguments it was
    assembled with in its own `meta/forge_build.json` (written before its final rename), so a kill
    between that rename and the manifest's update cannot make a finished dataset look unfinished."""
    manifest_path = work / "manifest.json"
    old: dict = {}
    if manifest_path.exists():
        try:
            old = json.loads(manifest_path.read_text())
        except json.JSONDecodeError as e:
            if kept_work:
                raise BuildError(f"{manifest_path} is corrupted; delete {work} to start over") from e
    bad = sorted(k for k in manifest if old and old.get(k) != manifest[k] and k not in reusable)
    if bad and kept_work:
        raise BuildError(
            f"{work} holds a {noun} with other {', '.join(bad)} "
            f"({', '.join(f'{k}={old.get(k)}' for k in bad)}); rerun with the same arguments, "
            f"or choose a new --root"
        )
    if not root.exists():
        return False
    if not (root / "meta" / "info.json").exists():
        if old.get("complete"):
            raise BuildError(f"{root} is marked complete but has no meta/info.json; delete it and {work} and redo it")
        raise BuildError(f"--root {root} exists and is not a finished {command} dataset; choose a new --root or "
                         "delete it")
    built_file = root / "meta" / BUILD_META
    if built_file.exists():
        built = json.loads(built_file.read_text())
        differ = sorted(k for k in manifest if built.get(k) != manifest[k])
        if not differ:
            if not old.get("complete") and manifest_path.exists():
                write_json_atomic(manifest_path, {**old, **manifest, "complete": True})
            return True
        if set(differ) <= reusable:
            return False  # reassemble with the new arguments, then replace root
        raise BuildError(f"{root} holds a dataset made with other {', '.join(differ)}; choose a new --root")
    if old.get("complete") and not any(old.get(k) != manifest[k] for k in manifest):
        return True  # a dataset from before forge_build.json
    raise BuildError(f"--root {root} exists and is not a finished {command} dataset; choose a new --root or delete it")


def replace_dir(new: Path, dest: Path) -> None:
    """Rename `new` to `dest`, replacing a previous `dest` (kept as DEST.old until `new` is in place)."""
    if dest.exists():
        old = dest.with_name(dest.name + ".old")
        if old.exists():
            shutil.rmtree(old)
        os.replace(dest, old)
        os.replace(new, dest)
        shutil.rmtree(old)
    else:
        os.replace(new, dest)


def paper_card() -> dict:
    """The paper's fields of a dataset card (LeRobotDataset.push_to_hub's card kwargs)."""
    return {
        "paper": "FORGE: Towards Functional Tool-Use Generalization via Keypoint Trajectory Reasoning",
        "url": PAPER_URL,
        "citation_bibtex": "@article{zhou2026forge,\n  title={FORGE: Towards Functional Tool-Use Generalization via "
                           "Keypoint Trajectory Reasoning},\n  author={Zhou, Chuhao and others}\n}",
    }
