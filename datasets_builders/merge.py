"""forge-merge: several FORGE datasets (forge-build-sim, forge-convert-real) -> one LeRobotDataset.

    forge-merge --inputs data/toolhit,data/franka_forge --root data/both --repo-id USER/both

A thin wrapper around LeRobot's own merge (`lerobot.datasets.dataset_tools.merge_datasets`, what
`lerobot-edit-dataset --operation.type merge` runs; it works on our datasets since their keypoint
features are flat vectors). LeRobot's merge needs identical features, so first, with LeRobot's own
`modify_features`, each input loses the features that are not in every input (e.g. the simulator's
`hit_index`, `target_pos`; noted) and gets `tool_index` remapped to one tool list (ToolHit's 7
first, as the two builders write it) where its own list differs; then the merge, and our meta file
`meta/forge_merge.json` (sources, each by its folder relative to ROOT and its repo id; tools; dropped
features). Videos are copied, not re-encoded.

Everything is written under `ROOT.tmp/` and the merged dataset is renamed to `ROOT` when finalized;
a killed merge leaves no `ROOT` and is redone from the start by the same command.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
from pathlib import Path

import numpy as np

from lerobot_forge.spec import SEEN_TOOLS, TOOLS

from .dataset_format import BUILD_META, SPLITS_FILE, BuildError
from .quiet import progress_bars_off, quiet

# LeRobot's own per-frame columns, written by its writer itself
_AUTO = {"timestamp", "frame_index", "episode_index", "index", "task_index"}


def _tools_of(root: Path) -> list[str]:
    """the tool list an input's tool_index points into"""
    real = root / "meta" / "forge_real.json"
    return json.loads(real.read_text())["tools"] if real.exists() else list(TOOLS)


def _repo_id_of(root: Path) -> str | None:
    """an input's repo id, as its builder recorded it (meta/forge_build.json), else None"""
    build = root / "meta" / BUILD_META
    return json.loads(build.read_text()).get("repo_id") if build.exists() else None


def _merge_toolhit_meta(inputs: list[Path], meta: Path) -> str:
    """forge-build-sim's own meta files (toolhit_episodes.jsonl, SPLITS_FILE) for the merged dataset,
    episodes renumbered in merge order, so the split recipe (forge-benchmark's splits, stage 1 / stage 2 episode
    lists) keeps working on merged per-tool builds. Written only when every input is a forge-build-sim build."""
    tables = []
    for p in inputs:
        f = Path(p) / "meta" / "toolhit_episodes.jsonl"
        if not f.exists():
            return "not written: not every input is a forge-build-sim build (a converted recording has no episode table)"
        tables.append([json.loads(x) for x in f.read_text().splitlines() if x.strip()])
    rows = [r | {"episode_index": i} for i, r in enumerate(r for t in tables for r in t)]
    for r in rows:
        r.pop("source_episode_index", None)
    per_tool: dict[str, list[int]] = {}
    for r in rows:
        per_tool.setdefault(r["tool"], []).append(r["episode_index"])
    split_inline = [t for t, eps in per_tool.items() if eps != list(range(eps[0], eps[-1] + 1))]
    if split_inline:
        return (f"not written: the episodes of {split_inline} are not contiguous in the merge order; list each tool's "
                "inputs next to each other in --inputs")
    (meta / "toolhit_episodes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    (meta / SPLITS_FILE).write_text(json.dumps({
        "episode_ranges_per_tool": {t: [eps[0], eps[-1] + 1] for t, eps in per_tool.items()},
        "stage1_keypoints_all_tools": list(range(len(rows))),
        "stage2_actions_seen_tools": [i for t in SEEN_TOOLS if t in per_tool for i in per_tool[t]],
        "seen_tools": [t for t in SEEN_TOOLS if t in per_tool],
        "split_datasets": {},
    }, indent=1))
    return "written"


def merge(inputs: list[Path], root: Path, repo_id: str) -> dict:
    from lerobot.datasets.dataset_tools import merge_datasets, modify_features
    from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata

    root, tmp = Path(root), Path(root).with_name(Path(root).name + ".tmp")
    if root.exists():
        raise BuildError(f"--root {root} exists; choose a new --root or delete it")
    resolved = [Path(p).resolve() for p in inputs]
    if len(set(resolved)) < len(resolved):
        raise BuildError("--inputs names the same dataset twice; each episode would be merged twice")
    metas = []
    for p in inputs:
        if not (Path(p) / "meta" / "info.json").exists():
            raise BuildError(f"--inputs {p} is not a LeRobotDataset (no meta/info.json)")
        metas.append(LeRobotDatasetMetadata(f"local/{Path(p).name}", root=p))
    first = metas[0]
    for p, m in zip(inputs[1:], metas[1:], strict=True):
        if m.fps != first.fps:
            raise BuildError(f"--inputs {p} records at {m.fps} fps, {inputs[0]} at {first.fps}; one dataset has one fps")
        if m.robot_type != first.robot_type:
            raise BuildError(f"--inputs {p} is robot_type {m.robot_type!r}, {inputs[0]} {first.robot_type!r}; convert "
                             f"with the same --robot-type")
    common = [k for k in first.features if k not in _AUTO and all(k in m.features for m in metas)]
    for k in common:
        shapes = {tuple(m.features[k]["shape"]) for m in metas}
        dtypes = {m.features[k]["dtype"] for m in metas}
        if len(shapes) > 1 or len(dtypes) > 1:
            raise BuildError(f"feature {k} differs between the inputs ({sorted(shapes)}, {sorted(dtypes)}); convert "
                             f"them alike (e.g. forge-convert-real --image-size)")
        names = {json.dumps(m.features[k].get("names")) for m in metas}
        if len(names) > 1 and first.features[k]["dtype"] != "video":
            raise BuildError(f"feature {k} has different names in the inputs ({', '.join(sorted(names))[:200]}); "
                             f"convert them alike (forge-convert-real's default --state-keys give ToolHit's state)")
    dropped = sorted({k for m in metas for k in m.features if k not in _AUTO and k not in common})
    tools = list(TOOLS)
    for p in inputs:
        tools += [t for t in _tools_of(Path(p)) if t not in tools]
    if tmp.exists():
        shutil.rmtree(tmp)  # a killed merge: redo it
    tmp.mkdir(parents=True)
    parts, sources, start = [], [], 0
    for n, (p, m) in enumerate(zip(inputs, metas, strict=True)):
        ds = LeRobotDataset(m.repo_id, root=p)
        remove = [k for k in m.features if k not in _AUTO and k not in common]
        remap = np.array([tools.index(t) for t in _tools_of(Path(p))])
        add = {}
        if "tool_index" in common and not np.array_equal(remap, np.arange(len(remap))):
            values = remap[np.asarray(ds.hf_dataset["tool_index"]).reshape(-1)].reshape(-1, 1).astype(np.int64)
            add = {"tool_index": (values, {k: v for k, v in m.features["tool_index"].items() if k != "info"})}
            remove.append("tool_index")
        if remove or add:  # LeRobot's own feature editing, into a scratch copy
            with progress_bars_off():
                ds = modify_features(ds, add_features=add or None, remove_features=remove or None,
                                     output_dir=tmp / f"input_{n}", repo_id=f"{m.repo_id}_{n}")
        parts.append(ds)
        # each input by its folder relative to the merged dataset and its repo id, never a local absolute path
        sources.append({"path": Path(os.path.relpath(Path(p).resolve(), root.resolve())).as_posix(),
                        "repo_id": _repo_id_of(Path(p)), "episodes": [start, start + m.total_episodes]})
        start += m.total_episodes
    out = tmp / "merged"
    with progress_bars_off():
        merge_datasets(parts, output_repo_id=repo_id, output_dir=out)
    summary = {"sources": sources, "tools": tools, "dropped_features": dropped,
               "toolhit_meta": _merge_toolhit_meta(inputs, out / "meta")}
    (out / "meta" / "forge_merge.json").write_text(json.dumps(summary, indent=1))
    os.replace(out, root)
    shutil.rmtree(tmp)
    return summary


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="forge-merge", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--inputs", required=True, help="comma list of dataset roots, merged in this order")
    p.add_argument("--root", type=Path, required=True, help="output dataset folder (must not exist)")
    p.add_argument("--repo-id", required=True, help="USER/NAME of the output dataset")
    p.add_argument("--verbose", action="store_true", help="the libraries' own logs too (SVT-AV1, torchcodec, datasets)")
    args = p.parse_args(argv)
    quiet(args.verbose)
    try:
        inputs = [Path(x) for x in args.inputs.split(",") if x]
        if len(inputs) < 2:
            raise BuildError("--inputs: give at least two dataset roots, comma-separated")
        if "/" not in args.repo_id:
            raise BuildError(f"--repo-id {args.repo_id!r}: use the form USER/NAME")
        s = merge(inputs, args.root, args.repo_id)
        for given, src in zip(inputs, s["sources"], strict=True):
            print(f"  {given}: episodes {src['episodes'][0]}..{src['episodes'][1] - 1}")
        if s["dropped_features"]:
            print(f"dropped (not in every input): {', '.join(s['dropped_features'])}")
        print(f"dataset: {args.root} (LeRobotDataset('{args.repo_id}', root='{args.root}'))")
    except BuildError as e:
        print(f"forge-merge: error: {e}", file=sys.stderr)
        raise SystemExit(2) from None


if __name__ == "__main__":
    main()
