"""forge-convert-real on 210 corrupted inputs: every case ends in one line naming the problem, or in
a correct conversion; never a traceback, never a half-written dataset.

Corruptions, 10 random cases each (seeded): HDF5 files truncated, byte-flipped, missing a key, with a
field of the wrong dtype or shape, with NaN / inf, with images of the wrong dtype or shape; episode
folders with a truncated, byte-flipped or missing video, a table missing a field, with NaN or the
wrong number of rows, a corrupt info.json; annotation files truncated, with points of the wrong type
or outside the image, NaN, a missing episode, the wrong top-level type or tool.
"""

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from forge_datasets.convert_real import main
from forge_datasets.export_sim import export, record_episodes, write_table

REPO = "local/corrupt"
SIZE = 32
CASES = 10


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    """One scripted book episode, written as an HDF5 file and as an episode folder, with annotations."""
    eps = record_episodes(["book"], [1], 1, SIZE)
    root = tmp_path_factory.mktemp("clean")
    h5 = root / "demos.hdf5"
    folder = root / "episodes"
    return {"hdf5": (h5, export("hdf5", h5, eps, tool_clicks=1)),
            "folder": (folder, export("folder", folder, eps, tool_clicks=1))}


def outcome(fmt, inp, ann, root, capsys) -> str:
    try:
        main(["--input", str(inp), "--format", fmt, "--annotations", str(ann), "--root", str(root), "--repo-id", REPO])
    except SystemExit as e:
        assert e.code == 2, f"exit {e.code}"
        lines = [x for x in capsys.readouterr().err.replace("\r", "\n").splitlines() if "forge-convert-real" in x]
        assert len(lines) == 1 and lines[0].startswith("forge-convert-real: error: "), lines
        assert not root.exists() and not root.with_name(root.name + ".tmp").exists(), "half-written output"
        return "error"
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset(REPO, root=root)
    assert ds.meta.total_episodes == 1 and np.isfinite(np.asarray(ds.hf_dataset["observation.state"])).all()
    return "converted"


def truncate_file(path: Path, rng) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: int(rng.integers(0, len(data)))])


def flip_bytes(path: Path, rng, n: int = 32) -> None:
    """XOR n consecutive bytes at a random place with random non-zero values."""
    data = bytearray(path.read_bytes())
    i = int(rng.integers(0, len(data) - n))
    for j in range(i, i + n):
        data[j] ^= int(rng.integers(1, 256))
    path.write_bytes(bytes(data))


def h5_mutations(rng):
    def fields(f):
        obs = f["data/demo_0/obs"]
        return [f"data/demo_0/obs/{k}" for k in obs if not k.endswith("_image")] + ["data/demo_0/actions"]

    def truncate(path):
        truncate_file(path, rng)

    def flip(path):
        flip_bytes(path, rng)

    def with_file(edit):
        def run(path):
            with h5py.File(path, "a") as f:
                edit(f)
        return run

    def delete(f):
        del f[rng.choice(fields(f))]

    def wrong_dtype(f):
        key = rng.choice(fields(f))
        n = len(f[key])
        del f[key]
        f[key] = np.array([b"x"] * n)

    def wrong_shape(f):
        key = rng.choice(fields(f))
        v = f[key][()]
        del f[key]
        f[key] = v[:-1] if rng.random() < 0.5 else v.reshape(len(v), -1)[:, :-1]

    def nan(f):
        key = rng.choice(fields(f))
        v = f[key][()].astype(np.float64)
        v.reshape(len(v), -1)[int(rng.integers(0, len(v))), 0] = rng.choice([np.nan, np.inf, -np.inf])
        f[key][...] = v

    def images(f):
        key = "data/demo_0/obs/agentview_image"
        v = f[key][()]
        del f[key]
        f[key] = v.astype(np.float32) if rng.random() < 0.5 else v[..., :2]

    return {"truncate": truncate, "flip": flip, "delete": with_file(delete), "dtype": with_file(wrong_dtype),
            "shape": with_file(wrong_shape), "nan": with_file(nan), "images": with_file(images)}


def folder_mutations(rng):
    def ep(path):
        return sorted(p for p in path.iterdir() if p.is_dir())[0]

    def video(path):
        return next(ep(path).glob("*.mp4"))

    def truncate(path):
        truncate_file(video(path), rng)

    def flip(path):
        flip_bytes(video(path), rng)

    def no_video(path):
        video(path).unlink()

    def table_edit(edit):
        def run(path):
            t = ep(path) / "data.npz"
            table = dict(np.load(t))
            edit(table)
            write_table(t, table)
        return run

    def drop(table):
        del table[rng.choice(sorted(table))]

    def nan(table):
        key = rng.choice(sorted(k for k in table if table[k].dtype.kind == "f"))
        v = table[key].astype(np.float64)
        v.reshape(len(v), -1)[int(rng.integers(0, len(v))), 0] = rng.choice([np.nan, np.inf])
        table[key] = v

    def rows(table):
        key = rng.choice(sorted(table))
        table[key] = table[key][:-int(rng.integers(1, 3))] if rng.random() < 0.5 else np.concatenate([table[key]] * 2)

    def info(path):
        (path / "info.json").write_text(rng.choice(["{", "[]", '{"fps": "fast"}', '{"fps": -1}', '{"fps": NaN}']))

    return {"truncate": truncate, "flip": flip, "no_video": no_video, "drop": table_edit(drop),
            "nan": table_edit(nan), "rows": table_edit(rows), "info": info}


def annotation_mutations(rng):
    def load(path):
        return json.loads(path.read_text())

    def truncate(path):
        text = path.read_text()
        path.write_text(text[: int(rng.integers(0, len(text) - 1))])

    def edit(change):
        def run(path):
            data = load(path)
            change(data, next(iter(data["episodes"].values())))
            path.write_text(json.dumps(data, allow_nan=True))
        return run

    def wrong_type(data, ann):
        options = ["12,3", [1, 2, 3], None, {"x": 1}, 5]
        ann[rng.choice(["hit_point", "target_point"])] = options[int(rng.integers(len(options)))]

    def outside(data, ann):
        ann[rng.choice(["hit_point", "target_point"])] = [float(rng.choice([-5, SIZE + 3])), float(rng.uniform(0, SIZE))]

    def nan(data, ann):
        ann[rng.choice(["hit_point", "target_point"])] = [float("nan"), 3.0]

    def missing(data, ann):
        data["episodes"] = {"someone_else": ann}

    def top(path):
        path.write_text(rng.choice(["[]", "42", '"text"', "null", '{"episodes": []}']))

    def tool(data, ann):
        options = [3, "", ["book"], {"name": "book"}]
        ann["tool"] = options[int(rng.integers(len(options)))]

    return {"truncate": truncate, "type": edit(wrong_type), "outside": edit(outside), "nan": edit(nan),
            "missing": edit(missing), "top": top, "tool": edit(tool)}


@pytest.mark.slow
def test_every_corrupted_input_is_a_one_line_error_or_a_correct_conversion(clean, tmp_path, capsys):
    rng = np.random.default_rng(2026)
    tally: dict[str, dict[str, int]] = {}
    n = 0
    for target, mutations in [("hdf5", h5_mutations(rng)), ("folder", folder_mutations(rng)),
                              ("annotations", annotation_mutations(rng))]:
        fmt = "hdf5" if target in ("hdf5", "annotations") else "folder"
        src, ann_src = clean[fmt]
        for name, mutate in mutations.items():
            for k in range(CASES):
                case = tmp_path / f"{target}_{name}_{k}"
                case.mkdir()
                inp, ann = case / src.name, case / ann_src.name
                (shutil.copytree if src.is_dir() else shutil.copy)(src, inp)
                shutil.copy(ann_src, ann)
                mutate(ann if target == "annotations" else inp)
                try:
                    result = outcome(fmt, inp, ann, case / "out", capsys)
                except AssertionError as e:
                    raise AssertionError(f"{target}/{name} case {k}: {e}") from None
                tally.setdefault(f"{target}/{name}", {}).setdefault(result, 0)
                tally[f"{target}/{name}"][result] += 1
                n += 1
    assert n >= 200
    print(json.dumps(tally))
    for key in ("hdf5/delete", "hdf5/nan", "folder/no_video", "annotations/missing", "annotations/top",
                "annotations/tool"):
        assert tally[key] == {"error": CASES}, (key, tally[key])
