"""forge-convert-real's refusals and recoveries on real rendered video (the conversions themselves:
test_convert_real.py, whose recordings and helpers these tests share): malformed inputs and annotations
give one-line errors naming the episode and the field, a killed or failed run resumes, damaged files
and out-of-range values are refused or clipped."""

import json
import os
import subprocess

import h5py
import numpy as np
import pytest
import test_convert_real
from test_convert_real import BIN, REPO, SIZE, columns, convert, error_of, write

from forge_datasets.convert_real import load_annotations, main
from forge_datasets.export_sim import record_episodes, write_table

episodes = test_convert_real.episodes  # the module-scoped fixture: the two scripted episodes (hammer, book)


def test_malformed_inputs_give_one_line_errors_naming_episode_and_field(episodes, tmp_path, capsys):
    def run(fmt, inp, ann, name):
        root = tmp_path / f"out_{name}"
        err = error_of(["--input", str(inp), "--format", fmt, "--annotations", str(ann), "--root", str(root),
                        "--repo-id", REPO], capsys)
        assert not root.exists() and not root.with_name(root.name + ".tmp").exists(), "half-written output"
        return err

    # missing key
    d = tmp_path / "missing"
    d.mkdir()
    inp, ann = write("hdf5", d, episodes)
    with h5py.File(inp, "a") as f:
        del f["data/demo_1/obs/robot0_eef_pos"]
    assert "episode demo_1: field eef_pos missing" in run("hdf5", inp, ann, "missing")
    # mismatched lengths
    d = tmp_path / "lengths"
    d.mkdir()
    inp, ann = write("folder", d, episodes)
    ep = sorted(inp.iterdir())[0]
    table = dict(np.load(ep / "data.npz"))
    table["actions"] = table["actions"][:-1]
    write_table(ep / "data.npz", table)
    err = run("folder", inp, ann, "lengths")
    assert f"episode {ep.name}: field actions has" in err and "frames" in err
    # unreadable video
    d = tmp_path / "video"
    d.mkdir()
    inp, ann = write("folder", d, episodes)
    ep = sorted(inp.iterdir())[1]
    (ep / "agentview.mp4").write_bytes(b"\x00not a video" * 100)
    assert f"episode {ep.name}: video" in run("folder", inp, ann, "video")
    # annotation outside the image
    d = tmp_path / "outside"
    d.mkdir()
    inp, ann = write("hdf5", d, episodes)
    data = json.loads(ann.read_text())
    data["episodes"]["demo_0"]["target_point"] = [SIZE + 5, 10]
    ann.write_text(json.dumps(data))
    err = run("hdf5", inp, ann, "outside")
    assert "episode demo_0: annotation target_point" in err and "outside" in err
    # fps missing: no info.json and no timestamps
    d = tmp_path / "fps"
    d.mkdir()
    inp, ann = write("folder", d, episodes, with_fps=False)
    for ep in inp.iterdir():
        table = dict(np.load(ep / "data.npz"))
        del table["timestamp"]
        write_table(ep / "data.npz", table)
    err = run("folder", inp, ann, "fps")
    assert "fps missing" in err and "episode" in err
    d = tmp_path / "fps_h5"
    d.mkdir()
    inp, ann = write("hdf5", d, episodes, with_fps=False)
    err = run("hdf5", inp, ann, "fps_h5")
    assert "fps missing" in err and "control_freq" in err and "--fps" in err
    # an episode nobody annotated
    data = json.loads(ann.read_text())
    del data["episodes"]["demo_1"]
    ann.write_text(json.dumps(data))
    err = error_of(["--input", str(inp), "--format", "hdf5", "--annotations", str(ann), "--root", str(tmp_path / "o"),
                    "--repo-id", REPO, "--fps", "20"], capsys)
    assert "episode demo_1: no annotation" in err


def test_first_frame_pngs_and_template_for_annotating(episodes, tmp_path, capsys):
    import cv2

    inp, _ = write("hdf5", tmp_path, episodes)
    main(["--input", str(inp), "--format", "hdf5", "--first-frames", str(tmp_path / "frames")])
    pngs = sorted((tmp_path / "frames").glob("*.png"))
    assert [p.stem for p in pngs] == ["demo_0", "demo_1"]
    img = cv2.imread(str(pngs[0]))
    assert min(img.shape[:2]) >= 512  # enlarged so the grid labels are legible
    template = json.loads((tmp_path / "frames" / "annotations_template.json").read_text())
    assert sorted(template["episodes"]) == ["demo_0", "demo_1"]
    # the template is the schema --annotations reads; unfilled, it says what is missing
    ann = tmp_path / "frames" / "annotations_template.json"
    assert load_annotations(ann)["demo_0"]["hit_point"] is None
    err = error_of(["--input", str(inp), "--format", "hdf5", "--annotations", str(ann), "--root", str(tmp_path / "o"),
                    "--repo-id", REPO], capsys)
    assert "episode demo_0: annotation hit_point missing" in err


def test_a_rerun_of_first_frames_keeps_the_annotations_a_person_wrote(episodes, tmp_path, capsys):
    inp, _ = write("hdf5", tmp_path, episodes)
    frames = tmp_path / "frames"
    main(["--input", str(inp), "--format", "hdf5", "--first-frames", str(frames)])
    template = frames / "annotations_template.json"
    filled = json.loads(template.read_text())
    filled["episodes"]["demo_0"].update(hit_point=[12, 20], target_point=[40, 33], tool="book", note="mine")
    del filled["episodes"]["demo_1"]  # an episode the person has not reached: the rerun adds it back blank
    template.write_text(json.dumps(filled))
    capsys.readouterr()
    main(["--input", str(inp), "--format", "hdf5", "--first-frames", str(frames)])
    assert "1 existing entries kept" in capsys.readouterr().out
    again = json.loads(template.read_text())["episodes"]
    assert again["demo_0"] == filled["episodes"]["demo_0"], "the clicks are still there"
    assert again["demo_1"]["hit_point"] is None
    assert not list(frames.glob("*.tmp"))
    # a half-edited file is never written over: one line, the file as it was
    template.write_text('{"episodes": {"demo_0": {"hit_point": [12, 20],')
    err = error_of(["--input", str(inp), "--format", "hdf5", "--first-frames", str(frames)], capsys)
    assert "is not an annotation template" in err and "nothing was written over it" in err
    assert template.read_text() == '{"episodes": {"demo_0": {"hit_point": [12, 20],'


def test_killed_conversion_resumes_without_loss_or_duplicates(tmp_path):
    import signal
    import time

    eps = record_episodes(["book", "shoe", "scoop"], [1, 2], 1, 64)
    inp, ann = write("folder", tmp_path, eps)
    root = tmp_path / "out"
    cmd = [str(BIN / "forge-convert-real"), "--input", str(inp), "--format", "folder", "--annotations", str(ann),
           "--root", str(root), "--repo-id", REPO]
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    cache = tmp_path / "out.build" / "episodes"

    def finished():  # an episode being written is `NAME.npz.tmpPID.npz` (np.savez adds .npz): not finished
        return [p for p in cache.glob("*.npz") if ".tmp" not in p.name] if cache.exists() else []

    deadline = time.time() + 300
    while time.time() < deadline and not finished() and proc.poll() is None:
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = {p.name: p.stat().st_mtime_ns for p in finished()}
    assert 1 <= len(done) < len(eps), f"killed too late to test a resume: {sorted(done)}"
    assert not root.exists()
    rerun = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert rerun.returncode == 0, rerun.stderr[-3000:]
    assert all((cache / n).stat().st_mtime_ns == t for n, t in done.items()), "finished episodes were redone"
    assert not list(cache.glob("*.tmp*")), "the killed run's half-written episode was left behind"
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset(REPO, root=root)
    assert ds.num_episodes == len(eps) and len(ds) == sum(len(e.actions) for e in eps)


def test_sam2_mask_through_the_real_package_when_installed(episodes, tmp_path):
    """The optional SAM2 path against the real `sam2` package (skipped where it is not installed):
    a local checkpoint of a randomly initialised SAM2.1-tiny, since no weights can be fetched here;
    this checks the integration (config, checkpoint loading, prompts, output), not mask quality."""
    pytest.importorskip("sam2")
    import torch
    from sam2.build_sam import build_sam2

    config = "configs/sam2.1/sam2.1_hiera_t.yaml"
    torch.manual_seed(0)
    ckpt = tmp_path / "sam2_random.pt"
    torch.save({"model": build_sam2(config, None, device="cpu").state_dict()}, ckpt)
    inp, ann = write("hdf5", tmp_path, episodes[1:])
    ds = convert("hdf5", inp, ann, tmp_path / "out", "--mask", "sam2", "--sam2-checkpoint", str(ckpt),
                 "--sam2-config", config)
    assert ds.num_episodes == 1
    assert json.loads((tmp_path / "out" / "meta" / "forge_real.json").read_text())["mask"] == "sam2"


def test_a_failed_validation_does_not_lock_out_the_corrected_rerun(episodes, tmp_path, capsys):
    """A run that stops on a missing field kept nothing: the rerun with --state-keys fixed (or another
    input) converts into the same --root."""
    inp, ann = write("hdf5", tmp_path, episodes)
    with h5py.File(inp, "a") as f:
        for demo in f["data"]:
            del f[f"data/{demo}/obs/robot0_joint_vel"]
    root = tmp_path / "out"
    base = ["--input", str(inp), "--format", "hdf5", "--annotations", str(ann), "--root", str(root), "--repo-id", REPO]
    assert "field joint_vel missing" in error_of(base, capsys)
    assert not root.exists()
    main([*base, "--state-keys", "joint_pos,eef_pos,eef_quat,gripper_qpos"])
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    assert LeRobotDataset(REPO, root=root).meta.features["observation.state"]["shape"][0] == 7 + 3 + 4 + 2


def test_out_of_range_actions_are_clipped_and_bad_values_refused(episodes, tmp_path, capsys):
    d = tmp_path / "clip"
    d.mkdir()
    inp, ann = write("hdf5", d, episodes)
    with h5py.File(inp, "a") as f:
        a = f["data/demo_0/actions"][...]
        a[3, 0] = 1e30
        a[4, 2] = -7.0
        f["data/demo_0/actions"][...] = a
    ds = convert("hdf5", inp, ann, d / "out")
    assert "clipped 2 of" in capsys.readouterr().err
    actions = columns(ds, "action")
    assert actions.max() <= 1.0 and actions.min() >= -1.0
    stats = ds.meta.stats["action"]
    assert np.all(np.isfinite(stats["mean"])) and np.all(np.isfinite(stats["std"])) and np.abs(stats["mean"]).max() <= 1

    d = tmp_path / "quat"
    d.mkdir()
    inp, ann = write("hdf5", d, episodes)
    with h5py.File(inp, "a") as f:
        q = f["data/demo_1/obs/robot0_eef_quat"][...]
        q[2] = 0.0
        f["data/demo_1/obs/robot0_eef_quat"][...] = q
    err = error_of(["--input", str(inp), "--format", "hdf5", "--annotations", str(ann), "--root", str(d / "out"),
                    "--repo-id", REPO], capsys)
    assert "episode demo_1: field eef_quat row 2 is a zero quaternion" in err and not (d / "out").exists()

    d = tmp_path / "empty"
    d.mkdir()
    inp, ann = write("hdf5", d, episodes)
    with h5py.File(inp, "a") as f:
        g = f["data/demo_0"]
        for key in list(g["obs"]):
            data = g[f"obs/{key}"][:0]
            del g[f"obs/{key}"]
            g[f"obs/{key}"] = data
        data = g["actions"][:0]
        del g["actions"]
        g["actions"] = data
    err = error_of(["--input", str(inp), "--format", "hdf5", "--annotations", str(ann), "--root", str(d / "out"),
                    "--repo-id", REPO], capsys)
    assert "episode demo_0" in err and ("0 frame" in err or "empty" in err), err


def test_a_damaged_hdf5_is_a_one_line_error_or_a_conversion(episodes, tmp_path, capsys):
    """Byte flips anywhere in the file: h5py's OSError from a damaged chunk or header becomes one line
    naming the episode (or the file); a flip that hits no structure converts."""
    clean, ann = write("hdf5", tmp_path, episodes)
    data = bytearray(clean.read_bytes())
    rng = np.random.default_rng(0)
    outcomes = set()
    for case in range(12):
        bad = bytearray(data)
        start = int(rng.integers(0, len(bad) - 64))
        for i in range(start, start + 64):
            bad[i] ^= 0xFF
        inp = tmp_path / f"flip{case}.hdf5"
        inp.write_bytes(bytes(bad))
        ann_case = tmp_path / f"flip{case}.hdf5.annotations.json"
        ann_case.write_text(ann.read_text())
        argv = ["--input", str(inp), "--format", "hdf5", "--annotations", str(ann_case), "--root",
                str(tmp_path / f"out{case}"), "--repo-id", REPO]
        try:
            main(argv)
            outcomes.add("converted")
        except SystemExit as e:
            assert e.code == 2
            lines = [x for x in capsys.readouterr().err.replace("\r", "\n").splitlines() if "forge-convert-real" in x]
            assert len(lines) == 1 and lines[0].startswith("forge-convert-real: error: "), lines
            assert not (tmp_path / f"out{case}").exists()
            outcomes.add("error")
    assert "error" in outcomes
