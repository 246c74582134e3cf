"""The dataset format both builders write (forge-build-sim, forge-convert-real) and the helpers they
share: FORGE's feature layout, the future-keypoint windows, atomic writes, the resume rule, the split
datasets' folders and a dataset's identity. The builders, the merge and the readers import from here,
so no builder depends on another. The values (feature keys, names, sizes, the format version) are
lerobot_forge.spec's; nothing here imports the simulator.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path

import numpy as np

from lerobot_forge.spec import (
    ACTION_NAMES,
    ENV_STATE_DIM,
    ENV_STATE_NAMES,
    HORIZON,
    KEYPOINT_NAMES,
    KEYPOINTS_FUTURE_IS_PAD,
    N_KEYPOINTS,
    OBS_KEYPOINTS,
    OBS_KEYPOINTS_FUTURE,
    OBS_KEYPOINTS_VISIBLE,
    PAPER_URL,
)

from . import quiet as _quiet  # noqa: F401  (the quiet defaults: SVT-AV1's banner, torchcodec's traceback)


class BuildError(RuntimeError):
    """A problem with the inputs or the output folders; the message says what to do."""


def keypoint_features() -> dict:
    """FORGE's keypoint features, the same in the sim and the real-data builders. Flat vectors with
    names, as LeRobot's own datasets store state (its edit tools and viewer handle 1-D features; the
    (7, 2) / (8, 7, 2) arrays hit huggingface/lerobot#2445); the policy reshapes them. Layout:
    keypoints[2k:2k+2] = (x, y) of point k; keypoints_future[14h + 2k : 14h + 2k + 2] = point k at t+1+h."""
    xy = [f"{k}_{a}" for k in KEYPOINT_NAMES for a in "xy"]
    return {
        OBS_KEYPOINTS: {"dtype": "float32", "shape": (2 * N_KEYPOINTS,), "names": xy},
        OBS_KEYPOINTS_VISIBLE: {"dtype": "float32", "shape": (N_KEYPOINTS,), "names": list(KEYPOINT_NAMES)},
        OBS_KEYPOINTS_FUTURE: {
            "dtype": "float32", "shape": (HORIZON * N_KEYPOINTS * 2,),
            "names": [f"t{h + 1}_{n}" for h in range(HORIZON) for n in xy],
        },
        # not an observation.* key: a training mask, never normalised or fed to a policy as state
        KEYPOINTS_FUTURE_IS_PAD: {"dtype": "bool", "shape": (HORIZON,), "names": [f"t{h + 1}" for h in range(HORIZON)]},
    }


ENV_STATE_FEATURE = {"dtype": "float32", "shape": (ENV_STATE_DIM,), "names": list(ENV_STATE_NAMES)}
ACTION_FEATURE = {"dtype": "float32", "shape": (len(ACTION_NAMES),), "names": list(ACTION_NAMES)}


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


# ---------------------------------------------------------------- split datasets and a dataset's identity
SPLITS_FILE = "toolhit_splits.json"  # DIR/meta/toolhit_splits.json: forge-build-sim's split recipe


def split_root(root: Path, split: str) -> Path:
    """DIR_<split>: the folder of a split dataset of DIR, beside it (forge-build-sim writes DIR_seen, DIR_unseen)."""
    root = Path(root)
    return root.with_name(f"{root.name}_{split}")


def split_record(root: Path, split: str, repo_id: str, tools) -> dict:
    """A split dataset's entry in DIR's toolhit_splits.json: its repo id, tools and folder relative to DIR
    ("../DIR_seen"), never the builder's absolute path, so a dataset reads the same after a move or a download."""
    return {"path": f"../{split_root(root, split).name}", "repo_id": repo_id, "tools": list(tools)}


def read_splits(root: Path) -> dict:
    """DIR's toolhit_splits.json with each split dataset's folder resolved into "root" (a Path). New files
    hold it relative to DIR ("path"); files written before hold the builder's absolute folder ("root"),
    used as before where it exists, else DIR_<split> beside DIR (the datasets moved together)."""
    root = Path(root)
    splits = json.loads((root / "meta" / SPLITS_FILE).read_text())
    for name, d in splits.get("split_datasets", {}).items():
        if "path" in d:
            d["root"] = Path(os.path.normpath(root / d["path"]))
        elif "root" in d:
            old = Path(d["root"])
            d["root"] = old if old.exists() or not split_root(root, name).exists() else split_root(root, name)
    return splits


def content_sha256(base: Path, files) -> str:
    """sha256 over `files` (under `base`) in sorted order, each as its path relative to `base`, a NUL, its bytes."""
    h = hashlib.sha256()
    for f in sorted(Path(x) for x in files):
        h.update(f.relative_to(base).as_posix().encode() + b"\0")
        with open(f, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()


def dataset_identity(root: Path, repo_id: str | None = None) -> dict:
    """What a benchmark records of the LeRobotDataset it ran on instead of a local path: its folder name,
    repo id (`repo_id`, else meta/forge_build.json's), episode and frame counts, and the sha256 of
    meta/info.json and meta/episodes/ (`content_sha256`), which any rebuild or edit changes."""
    root = Path(root)
    info = json.loads((root / "meta" / "info.json").read_text())
    build = root / "meta" / BUILD_META
    if repo_id is None and build.exists():
        repo_id = json.loads(build.read_text()).get("repo_id")
    files = [root / "meta" / "info.json", *(p for p in (root / "meta" / "episodes").rglob("*") if p.is_file())]
    out = {"folder": root.name, "repo_id": repo_id, "episodes": info["total_episodes"], "frames": info["total_frames"],
           "sha256": content_sha256(root, files)}
    built_with = json.loads(build.read_text()).get("built_with") if build.exists() else None
    return {**out, "built_with": built_with} if built_with else out
