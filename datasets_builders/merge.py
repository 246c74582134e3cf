"""forge-merge: several FORGE datasets (forge-build-sim, forge-convert-real) -> one LeRobotDataset.

    forge-merge --inputs data/toolhit,data/franka_forge --root data/both --repo-id USER/both

lerobot-train takes one dataset, and LeRobot's own merge (`lerobot-edit-dataset --operation.type=merge`)
fails on features with more than one dimension such as `observation.keypoints` (7, 2)
(huggingface/lerobot#2445, open at LeRobot 0.6.1). This copies every frame through LeRobot's writer
instead: the same features (those not in every input are dropped, with a note), `tool_index`
remapped to one tool list (ToolHit's 7 first, as the two builders write it), the inputs' episodes
one after another. Video is decoded and encoded again.

The output is written to `ROOT.tmp/` and renamed to `ROOT` when finalized; a killed merge leaves no
`ROOT` and is redone from the start by the same command (a merge is a copy: nothing else is lost).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from gym_toolhit import TOOLS

from .build_sim import BuildError
from .real_io import episode_items, image_to_uint8

# LeRobot's own per-frame columns, written by its writer itself
_AUTO = {"timestamp", "frame_index", "episode_index", "index", "task_index"}


def _tools_of(root: Path) -> list[str]:
    """the tool list an input's tool_index points into"""
    real = root / "meta" / "forge_real.json"
    return json.loads(real.read_text())["tools"] if real.exists() else list(TOOLS)


def merge(inputs: list[Path], root: Path, repo_id: str) -> dict:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata

    root, tmp = Path(root), Path(root).with_name(Path(root).name + ".tmp")
    if root.exists():
        raise BuildError(f"--root {root} exists; choose a new --root or delete it")
    metas = []
    for p in inputs:
        if not (Path(p) / "meta" / "info.json").exists():
            raise BuildError(f"--inputs {p} is not a LeRobotDataset (no meta/info.json)")
        metas.append(LeRobotDatasetMetadata(f"local/{Path(p).name}", root=p))
    first = metas[0]
    for p, m in zip(inputs[1:], metas[1:], strict=True):
        if m.fps != first.fps:
            raise BuildError(f"--inputs {p} records at {m.fps} fps, {inputs[0]} at {first.fps}; one dataset has one fps")
    common = [k for k in first.features if k not in _AUTO and all(k in m.features for m in metas)]
    for k in common:
        shapes = {tuple(m.features[k]["shape"]) for m in metas}
        dtypes = {m.features[k]["dtype"] for m in metas}
        if len(shapes) > 1 or len(dtypes) > 1:
            raise BuildError(f"feature {k} differs between the inputs ({sorted(shapes)}, {sorted(dtypes)}); convert "
                             f"them alike (e.g. forge-convert-real --image-size)")
    dropped = sorted({k for m in metas for k in m.features if k not in _AUTO and k not in common})
    tools = list(TOOLS)
    for p in inputs:
        tools += [t for t in _tools_of(Path(p)) if t not in tools]
    features = {k: {kk: v for kk, v in first.features[k].items() if kk != "info"} for k in common}
    if tmp.exists():
        shutil.rmtree(tmp)  # a killed merge: redo it
    out = LeRobotDataset.create(repo_id=repo_id, fps=first.fps, features=features, root=tmp,
                                robot_type=first.robot_type, use_videos=True)
    sources = []
    try:
        for p, m in zip(inputs, metas, strict=True):
            ds = LeRobotDataset(m.repo_id, root=p)
            remap = np.array([tools.index(t) for t in _tools_of(Path(p))])
            start = out.meta.total_episodes
            for ep in tqdm(range(m.total_episodes), desc=f"merge {Path(p).name}", unit="ep"):
                for item in episode_items(ds, ep):
                    frame = {"task": item["task"]}
                    for k in common:
                        dtype = features[k]["dtype"]
                        if dtype in ("video", "image"):
                            v = image_to_uint8(item[k])
                        else:  # the reader hands (1,) features back as scalars
                            v = np.asarray(item[k].numpy(), dtype=dtype).reshape(features[k]["shape"])
                            if k == "tool_index":
                                v = remap[v]
                        frame[k] = v
                    out.add_frame(frame)
                out.save_episode()
            sources.append({"root": str(Path(p).resolve()), "episodes": [start, out.meta.total_episodes]})
    finally:
        out.finalize()
    summary = {"sources": sources, "tools": tools, "dropped_features": dropped}
    (tmp / "meta" / "forge_merge.json").write_text(json.dumps(summary, indent=1))
    os.replace(tmp, root)
    return summary


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="forge-merge", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--inputs", required=True, help="comma list of dataset roots, merged in this order")
    p.add_argument("--root", type=Path, required=True, help="output dataset folder (must not exist)")
    p.add_argument("--repo-id", required=True, help="USER/NAME of the output dataset")
    args = p.parse_args(argv)
    try:
        inputs = [Path(x) for x in args.inputs.split(",") if x]
        if len(inputs) < 2:
            raise BuildError("--inputs: give at least two dataset roots, comma-separated")
        if "/" not in args.repo_id:
            raise BuildError(f"--repo-id {args.repo_id!r}: use the form USER/NAME")
        s = merge(inputs, args.root, args.repo_id)
        for src in s["sources"]:
            print(f"  {src['root']}: episodes {src['episodes'][0]}..{src['episodes'][1] - 1}")
        if s["dropped_features"]:
            print(f"dropped (not in every input): {', '.join(s['dropped_features'])}")
        print(f"dataset: {args.root} (LeRobotDataset('{args.repo_id}', root='{args.root}'))")
    except BuildError as e:
        print(f"forge-merge: error: {e}", file=sys.stderr)
        raise SystemExit(2) from None


if __name__ == "__main__":
    main()
