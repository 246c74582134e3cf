"""forge-convert-real's annotations: the first-frame hitting and target points a person marks per
episode (JSON or CSV, globs allowed), checked against the frame, and the first-frame PNGs with a
pixel grid (and an annotation template) to mark them on."""

from __future__ import annotations

import csv
import fnmatch
import hashlib
import json
from pathlib import Path

import numpy as np
from tqdm import tqdm

from .real_io import ConvertError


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


def write_first_frames(episodes, out: Path) -> tuple[list[Path], int, int]:
    """One PNG per episode: the first frame, enlarged to >= 512 px, with a labelled pixel grid, so
    the hitting and target point can be read off without a GUI; plus an annotation template (see
    write_template: a filled one is kept). Returns (the PNGs, template entries kept, entries added)."""
    import cv2

    out.mkdir(parents=True, exist_ok=True)
    read_template(out / "annotations_template.json")  # a broken one stops us before the PNGs, not after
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
        template[name] = dict(BLANK)
    kept, added = write_template(out / "annotations_template.json", template)
    return written, kept, added


BLANK = {"hit_point": None, "target_point": None, "tool": None, "pattern": 1}


def read_template(path: Path) -> dict[str, dict]:
    """The episodes of an existing template at `path` ({} when there is none); ConvertError, leaving the file
    alone, when it is not one."""
    if not path.exists():
        return {}
    try:
        old = json.loads(path.read_text())["episodes"]
        if not isinstance(old, dict):
            raise TypeError(f"'episodes' is a {type(old).__name__}, not a mapping")
    except (ValueError, KeyError, TypeError) as e:
        raise ConvertError(f"{path} exists and is not an annotation template ({type(e).__name__}: {e}); fix it, "
                           "or move it away for a fresh one: nothing was written over it") from None
    return old


def write_template(path: Path, template: dict[str, dict]) -> tuple[int, int]:
    """Write the annotation template, keeping whatever a person already wrote into one at `path`: its
    entries stay as they are (with any fields or episodes the new one lacks) and only episodes it has no
    entry for are added blank. Returns (entries kept, entries added). A file that is not an annotation
    template (e.g. half-edited JSON) is never touched: ConvertError."""
    old = read_template(path)
    added = {k: v for k, v in template.items() if k not in old}
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps({"episodes": {**old, **added}}, indent=1))
    tmp.replace(path)  # all or nothing: a kill never leaves half a file where the clicks were
    return len(old), len(added)


def annotation_key(ann: dict) -> str:
    """A short hash of a checked annotation: an episode's cached keypoints are reused while it is the same."""
    return hashlib.sha256(json.dumps(ann, sort_keys=True).encode()).hexdigest()[:16]

