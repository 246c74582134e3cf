"""forge-convert-real on real rendered video: ToolHit episodes written as robomimic HDF5, episode folders
(MP4 or PNG + npz / parquet / CSV) and a LeRobotDataset, converted and checked against the simulator.
The refusals and the recovery from killed or damaged runs: test_convert_real_errors.py."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from forge_datasets.convert_real import RealConverter, main
from forge_datasets.export_sim import export, record_episodes, tracking_errors
from forge_datasets.real_actions import absolute_to_delta
from forge_datasets.real_io import open_input
from forge_datasets.tracking import DEFAULT_TRACKER
from gym_toolhit import TOOLS
from lerobot_forge.spec import HORIZON

REPO = "local/franka_test"
BIN = Path(sys.executable).parent
SIZE = 96


@pytest.fixture(scope="module")
def episodes():
    """Two real scripted ToolHit episodes with the camera on (hammer and book, setting 1); the hammer
    strikes with its butt (the wooden handle's end, next to the fingers), the book with its bottom middle."""
    return record_episodes(["hammer", "book"], [1], 1, SIZE, hit_near={"hammer": (-0.05, -0.016), "book": (0.06, -0.205)})


def write(fmt, where: Path, eps, **kw) -> tuple[Path, Path]:
    """`eps` in shape `fmt`, annotated with the hitting point, the target point and one click on the
    tool (the hammer's hitting point is next to the fingers: from that click alone GrabCut takes the
    fingers for the tool; benchmarks/tracking_accuracy.py measures both ways)."""
    inp = where / {"hdf5": "demos.hdf5", "folder": "episodes", "lerobot": "raw_lerobot"}[fmt]
    return inp, export(fmt, inp, eps, tool_clicks=1, **kw)


def convert(fmt, inp, ann, root, *extra):
    main(["--input", str(inp), "--format", fmt, "--annotations", str(ann), "--root", str(root), "--repo-id", REPO, *extra])
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset(REPO, root=root)


def columns(ds, key):
    """A feature's column; keypoint features (stored flat, named) as (N, 7, 2) and (N, 8, 7, 2)."""
    x = np.stack([np.asarray(x) for x in ds.hf_dataset[key]])
    shape = {"observation.keypoints": (7, 2), "observation.keypoints_future": (HORIZON, 7, 2)}.get(key)
    return x.reshape(-1, *shape) if shape else x


@pytest.fixture(scope="module")
def converted(episodes, tmp_path_factory):
    """The HDF5 shape converted once; reused by the tests that only read the result."""
    tmp = tmp_path_factory.mktemp("conv")
    inp, ann = write("hdf5", tmp, episodes)
    return convert("hdf5", inp, ann, tmp / "out"), tmp


SHAPES = {
    "hdf5": ("hdf5", {}),
    "folder-mp4-npz": ("folder", {"table": "npz"}),
    "folder-png-parquet": ("folder", {"table": "parquet", "images": "png"}),
    "folder-mp4-csv": ("folder", {"table": "csv"}),
    "lerobot": ("lerobot", {}),
}


@pytest.mark.parametrize("shape", list(SHAPES))
def test_each_input_shape_converts_and_tracks_the_true_motion(shape, episodes, tmp_path):
    fmt, kw = SHAPES[shape]
    inp, ann = write(fmt, tmp_path, episodes, **kw)
    ds = convert(fmt, inp, ann, tmp_path / "out")
    assert ds.num_episodes == 2 and len(ds) == sum(len(e.actions) for e in episodes)
    f = ds.meta.features
    assert f["observation.images.agentview"]["shape"] == (SIZE, SIZE, 3)
    assert f["observation.keypoints"]["shape"] == (14,) and f["observation.keypoints"]["names"][:2] == ["hit_x", "hit_y"]
    assert f["observation.keypoints_future"]["shape"] == (HORIZON * 14,)
    assert f["observation.state"]["shape"] == (23,) and f["action"]["shape"] == (7,)
    assert f["observation.environment_state"]["shape"] == (4,)
    item = ds[0]
    assert item["observation.images.agentview"].shape == (3, SIZE, SIZE)
    # folder episodes are sorted by name (book before hammer); the others keep the recording order
    order = sorted(episodes, key=lambda e: e.name) if fmt == "folder" else episodes
    kps, ep_index = columns(ds, "observation.keypoints"), columns(ds, "episode_index").ravel()
    future, pad = columns(ds, "observation.keypoints_future"), columns(ds, "keypoints_future_is_pad")
    all_errors = []
    for i, e in enumerate(order):
        sel = ep_index == i
        np.testing.assert_allclose(columns(ds, "action")[sel], e.actions, atol=1e-6)
        np.testing.assert_allclose(columns(ds, "observation.state")[sel], e.agent_pos, atol=1e-6)
        k = kps[sel]
        # the annotated first frame is where the person clicked; environment_state holds it all episode
        np.testing.assert_allclose(k[0, :2], np.round(e.keypoints[0, :2]), atol=1e-4)
        np.testing.assert_allclose(columns(ds, "observation.environment_state")[sel], np.tile(k[0, :2].ravel(), (len(k), 1)))
        for t in range(len(k)):
            idx = np.minimum(np.arange(t + 1, t + 1 + HORIZON), len(k) - 1)
            np.testing.assert_array_equal(future[sel][t], k[idx])
            np.testing.assert_array_equal(pad[sel][t], np.arange(t + 1, t + 1 + HORIZON) >= len(k))
        errors, on_tool = tracking_errors(e, k)
        assert on_tool.sum() >= 3, f"{e.name}: only {on_tool.sum()} of 5 tool keypoints on the true tool"
        all_errors.append(errors)
    errors = np.concatenate(all_errors)
    print(f"{shape}: mean {errors.mean():.2f} px, p95 {np.percentile(errors, 95):.2f} px over {errors.size}")
    assert errors.mean() < 3.0 and np.percentile(errors, 95) < 9.0
    meta = [json.loads(x) for x in (tmp_path / "out" / "meta" / "forge_real_episodes.jsonl").read_text().splitlines()]
    assert [m["tool"] for m in meta] == [e.tool for e in order]


def test_absolute_targets_convert_back_to_the_recorded_deltas(episodes, tmp_path):
    inp, ann = write("hdf5", tmp_path, episodes)
    ds = convert("hdf5", inp, ann, tmp_path / "out", "--action-convention", "absolute", "--action-key", "actions_abs")
    np.testing.assert_allclose(columns(ds, "action"), np.concatenate([e.actions for e in episodes]), atol=1e-4)
    # the HDF5 holds robosuite's (x, y, z, w); read as (w, x, y, z) the state and rotations come out wrong
    wrong = convert("hdf5", inp, ann, tmp_path / "wrong", "--action-convention", "absolute", "--action-key",
                    "actions_abs", "--quat-order", "wxyz")
    agent_pos = np.concatenate([e.agent_pos for e in episodes])
    np.testing.assert_allclose(columns(ds, "observation.state"), agent_pos, atol=1e-6)
    assert np.abs(columns(wrong, "observation.state")[:, 17:21] - agent_pos[:, 17:21]).max() > 0.1
    assert np.abs(columns(wrong, "action")[:, 3:6] - columns(ds, "action")[:, 3:6]).max() > 0.1


def test_absolute_to_delta_is_the_controllers_inverse():
    rng = np.random.default_rng(0)
    pos, quat = rng.normal(size=(50, 3)), rng.normal(size=(50, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    zero = absolute_to_delta(np.hstack([pos, quat, np.ones((50, 1))]), pos, quat)
    np.testing.assert_allclose(zero, np.hstack([np.zeros((50, 6)), np.ones((50, 1))]), atol=1e-6)
    # 90 degrees about world z, 1 cm up, gripper open -> [0, 0, 0.2, 0, 0, (pi/2)/0.5 clipped to 1, -1]
    target = np.array([[0.0, 0.0, 0.01, np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4), 0.0]])
    out = absolute_to_delta(target, np.zeros((1, 3)), np.array([[1.0, 0, 0, 0]]), 0.05, 2.0)
    np.testing.assert_allclose(out, [[0, 0, 0.2, 0, 0, np.pi / 4, -1.0]], atol=1e-6)


def test_other_image_size_scales_the_keypoints(episodes, tmp_path):
    inp, ann = write("hdf5", tmp_path, episodes)
    small = convert("hdf5", inp, ann, tmp_path / "small", "--image-size", "48")
    assert small.meta.features["observation.images.agentview"]["shape"] == (48, 48, 3)
    np.testing.assert_allclose(columns(small, "observation.keypoints")[0, :2], np.round(episodes[0].keypoints[0, :2]) / 2,
                               atol=1e-4)


def test_rerun_resumes_and_redoes_only_what_changed(episodes, tmp_path):
    inp, ann = write("folder", tmp_path, episodes)
    root = tmp_path / "out"
    conv = RealConverter(inp, "folder", ann, root, REPO)
    _, listing = open_input("folder", inp, "agentview", None)
    conv.track(listing[:1])  # killed after the first episode
    first = conv._cache(listing[0][0])
    stamp = first.stat().st_mtime_ns
    (first.parent / "x.npz.tmp123.npz").write_bytes(b"half")  # an episode killed while being written
    (tmp_path / "out.tmp").mkdir()  # an assembly killed half-way
    (tmp_path / "out.tmp" / "junk").write_text("x")
    assert not root.exists()
    ds = convert("folder", inp, ann, root)
    assert ds.num_episodes == 2 and len(ds) == sum(len(e.actions) for e in episodes)
    assert first.stat().st_mtime_ns == stamp, "a finished episode was tracked again"
    assert not (tmp_path / "out.tmp").exists() and not list(first.parent.glob("*.tmp*"))
    # a complete dataset: the rerun is a no-op; a corrected annotation redoes only its episode
    convert("folder", inp, ann, root)
    data = json.loads(ann.read_text())
    name = listing[1][0]
    data["episodes"][name]["hit_point"][0] += 1
    ann.write_text(json.dumps(data))
    shutil.rmtree(root)
    conv.work.joinpath("manifest.json").write_text(json.dumps({**conv.manifest, "complete": False}))
    second = conv._cache(name)
    stamp2 = second.stat().st_mtime_ns
    convert("folder", inp, ann, root)
    assert first.stat().st_mtime_ns == stamp and second.stat().st_mtime_ns != stamp2


def error_of(argv, capsys) -> str:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    lines = [x for x in capsys.readouterr().err.replace("\r", "\n").splitlines() if "forge-convert-real" in x]
    assert len(lines) == 1 and lines[0].startswith("forge-convert-real: error: "), lines  # tqdm's bar aside
    return lines[0]


def test_conflicting_outputs_and_missing_extras_are_refused(converted, capsys, tmp_path):
    ds, tmp = converted
    inp, ann = tmp / "demos.hdf5", tmp / "demos.hdf5.annotations.json"
    base = ["--input", str(inp), "--format", "hdf5", "--annotations", str(ann), "--repo-id", REPO]
    assert "other camera" in error_of([*base, "--root", str(tmp / "out"), "--camera", "wrist"], capsys)
    assert "other tracker" in error_of([*base, "--root", str(tmp / "out"), "--tracker", "cotracker",
                                        "--cotracker-hub", str(tmp_path)], capsys)
    (tmp_path / "taken").mkdir()
    assert "not a finished forge-convert-real dataset" in error_of([*base, "--root", str(tmp_path / "taken")], capsys)
    assert "--sam2-checkpoint" in error_of([*base, "--root", str(tmp_path / "s"), "--mask", "sam2"], capsys)
    assert "sam2" in error_of([*base, "--root", str(tmp_path / "s2"), "--mask", "sam2", "--sam2-checkpoint", "x.pt",
                               "--sam2-config", "c.yaml"], capsys).lower()


def test_csv_annotations_with_a_glob(episodes, tmp_path):
    inp, ann = write("folder", tmp_path, episodes)
    data = json.loads(ann.read_text())["episodes"]
    rows = ["episode,hit_x,hit_y,target_x,target_y,tool,pattern"]
    for name, a in data.items():  # one exact row, and a glob for the other (a tool ToolHit does not have)
        key, tool = (name, "book") if name.startswith("book") else ("hammer_*", "spatula")
        rows.append(f"{key},{a['hit_point'][0]},{a['hit_point'][1]},{a['target_point'][0]},{a['target_point'][1]},"
                    f"{tool},2")
    csv_path = tmp_path / "ann.csv"
    csv_path.write_text("\n".join(rows) + "\n")
    ds = convert("folder", inp, csv_path, tmp_path / "out")
    assert set(columns(ds, "setting").ravel()) == {2}
    tools = json.loads((tmp_path / "out" / "meta" / "forge_real.json").read_text())["tools"]
    # ToolHit's tools keep their sim indices; others follow
    assert tools == [*TOOLS, "spatula"]
    assert set(columns(ds, "tool_index").ravel()) == {TOOLS.index("book"), len(TOOLS)}


@pytest.mark.slow
def test_forge_stage1_trains_on_the_converted_dataset(converted, tmp_path):
    ds, tmp = converted
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    proc = subprocess.run(
        [str(BIN / "lerobot-train"), f"--dataset.repo_id={REPO}", f"--dataset.root={tmp / 'out'}", "--policy.type=forge",
         "--policy.stage=keypoints", "--policy.device=cpu", "--policy.push_to_hub=false", "--policy.hidden_dim=64",
         "--policy.image_feature_dim=32", "--policy.keypoint_feature_dim=32", "--policy.num_blocks=1",
         "--policy.n_obs_steps=2", "--batch_size=4", "--steps=2", "--save_freq=2", "--num_workers=0",
         f"--output_dir={tmp_path / 's1'}", "--wandb.enable=false"],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert (tmp_path / "s1" / "checkpoints" / "last" / "pretrained_model" / "model.safetensors").exists()


@pytest.mark.slow
def test_one_forge_policy_trains_on_sim_and_real_merged(tiny_toolhit, episodes, tmp_path):
    """A forge-build-sim dataset and a converted one merge with forge-merge (LeRobot's own merge after
    LeRobot's own feature editing), and forge trains on the merge with lerobot-train."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    env = {**os.environ, "HF_HUB_OFFLINE": "1"}

    def run(*cmd):
        proc = subprocess.run([str(BIN / cmd[0]), *cmd[1:]], cwd=tmp_path, env=env, capture_output=True, text=True,
                              timeout=600)
        assert proc.returncode == 0, proc.stderr[-4000:]
        return proc.stdout

    inp, ann = write("hdf5", tmp_path, episodes)
    real = convert("hdf5", inp, ann, tmp_path / "real", "--image-size", "32")  # the sim build's 32 px
    out = run("forge-merge", "--inputs", f"{tiny_toolhit},{tmp_path / 'real'}", "--root", str(tmp_path / "both"),
              "--repo-id", "local/both")
    assert "dropped (not in every input): hit_index, hit_point, strike_pitch, target_pos" in out
    assert json.loads((tmp_path / "both" / "meta" / "forge_merge.json").read_text())["tools"][:7] == list(TOOLS)
    sim = LeRobotDataset("local/toolhit_tiny", root=tiny_toolhit)
    both = LeRobotDataset("local/both", root=tmp_path / "both")
    assert both.num_episodes == sim.num_episodes + real.num_episodes and len(both) == len(sim) + len(real)
    np.testing.assert_array_equal(columns(both, "observation.keypoints"),
                                  np.concatenate([columns(sim, "observation.keypoints"), columns(real, "observation.keypoints")]))
    np.testing.assert_array_equal(columns(both, "tool_index").ravel(),
                                  np.concatenate([columns(sim, "tool_index"), columns(real, "tool_index")]).ravel())
    run("lerobot-train", "--dataset.repo_id=local/both", f"--dataset.root={tmp_path / 'both'}", "--policy.type=forge",
        "--policy.stage=keypoints", "--policy.device=cpu", "--policy.push_to_hub=false", "--policy.hidden_dim=64",
        "--policy.image_feature_dim=32", "--policy.keypoint_feature_dim=32", "--policy.num_blocks=1",
        "--policy.n_obs_steps=2", "--batch_size=4", "--steps=2", "--save_freq=2", "--num_workers=0",
        f"--output_dir={tmp_path / 's1'}", "--wandb.enable=false")
    assert (tmp_path / "s1" / "checkpoints" / "last" / "pretrained_model" / "model.safetensors").exists()


def test_push_to_hub_uploads_with_a_dataset_card(converted, monkeypatch):
    ds, tmp = converted
    calls, cards = [], []

    class FakeApi:
        def __getattr__(self, name):
            return lambda *a, **k: calls.append((name, a, k))

    monkeypatch.setattr("lerobot.datasets.lerobot_dataset.HfApi", FakeApi)
    monkeypatch.setattr("huggingface_hub.DatasetCard.push_to_hub", lambda self, **k: cards.append((str(self), k)))
    RealConverter(tmp / "demos.hdf5", "hdf5", tmp / "demos.hdf5.annotations.json", tmp / "out", REPO).push_to_hub(private=True)
    assert [c[0] for c in calls][:2] == ["create_repo", "upload_folder"]
    assert calls[0][2]["repo_id"] == REPO and calls[0][2]["private"] is True
    assert Path(calls[1][2]["folder_path"]) == tmp / "out"
    text, kwargs = cards[0]
    assert kwargs["repo_id"] == REPO
    for needle in ("FORGE", "forge-convert-real", "observation.keypoints_future", "hammer", "Lucas-Kanade", "real-robot"):
        assert needle in text


def test_merge_refuses_datasets_that_differ(tiny_toolhit, converted, tmp_path, capsys):
    from forge_datasets.merge import main as merge_main

    _, tmp = converted  # 96 px; the sim build is 32 px
    with pytest.raises(SystemExit) as exc:
        merge_main(["--inputs", f"{tiny_toolhit},{tmp / 'out'}", "--root", str(tmp_path / "both"), "--repo-id", "local/b"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "feature observation.images.agentview differs" in err and "--image-size" in err
    assert not (tmp_path / "both").exists() and not (tmp_path / "both.tmp").exists()


def robosuite_copy(src: Path, dst: Path) -> None:
    """`src` as robosuite writes it: env_args "type": 1 and every camera image bottom row first (OpenGL)."""
    shutil.copy(src, dst)
    with h5py.File(dst, "r+") as f:
        args = json.loads(f["data"].attrs["env_args"])
        f["data"].attrs["env_args"] = json.dumps({**args, "type": 1})
        for demo in f["data"].values():
            key = next(k for k in demo["obs"] if k.endswith("_image"))
            frames = demo["obs"][key][()]
            del demo["obs"][key]
            demo["obs"].create_dataset(key, data=frames[:, ::-1])


def test_flipped_robosuite_recordings_come_out_upright(converted, capsys):
    """--flip-vertical auto turns robosuite's OpenGL images upright: first-frame PNGs, annotations (given in
    the upright image), mask, tracks and the dataset match the conversion of the upright recording."""
    import cv2

    upright, tmp = converted
    inp = tmp / "demos.hdf5"
    flipped = tmp / "robosuite.hdf5"
    robosuite_copy(inp, flipped)
    ann = tmp / "demos.hdf5.annotations.json"
    ds = convert("hdf5", flipped, ann, tmp / "flipped_out")
    assert "frames turned upright" in capsys.readouterr().out
    for key in ("observation.keypoints", "observation.keypoints_future", "observation.keypoints_visible",
                "observation.state", "action"):
        np.testing.assert_array_equal(columns(ds, key), columns(upright, key), err_msg=key)
    np.testing.assert_array_equal(ds[0]["observation.images.agentview"].numpy(),
                                  upright[0]["observation.images.agentview"].numpy())
    # the first-frame PNGs to annotate are upright too
    main(["--input", str(flipped), "--format", "hdf5", "--first-frames", str(tmp / "frames_flipped")])
    main(["--input", str(inp), "--format", "hdf5", "--first-frames", str(tmp / "frames_upright")])
    a = cv2.imread(str(tmp / "frames_flipped" / "demo_0.png"))
    b = cv2.imread(str(tmp / "frames_upright" / "demo_0.png"))
    np.testing.assert_array_equal(a, b)
    # kept as stored when asked: the images are then the other way up
    _, eps = open_input("hdf5", flipped, "agentview", None)
    _, eps_up = open_input("hdf5", inp, "agentview", None)
    np.testing.assert_array_equal(eps[0][1]().frames[:, ::-1], eps_up[0][1]().frames)
    from forge_datasets.real_io import resolve_flip

    assert resolve_flip("auto", "hdf5", flipped) and not resolve_flip("auto", "hdf5", inp)
    assert not resolve_flip("no", "hdf5", flipped) and resolve_flip("yes", "folder", inp)


@pytest.mark.parametrize("extra", [["--tracker", "lk", "--mask", "grabcut"], ["--mask", "motion"], ["--mask", "grabcut"]])
def test_the_other_trackers_and_masks_convert_and_track_the_true_motion(extra, episodes, tmp_path, capsys):
    """The options besides the defaults (benchmarks/tracking_offscene.py measures them all on robosuite
    recordings) run through the converter and follow the true motion on ToolHit video; the manifest records them."""
    inp, ann = write("hdf5", tmp_path, episodes)
    ds = convert("hdf5", inp, ann, tmp_path / "out", *extra)
    kps, ep_index = columns(ds, "observation.keypoints"), columns(ds, "episode_index").ravel()
    errs = []
    for i, e in enumerate(episodes):
        k = kps[ep_index == i]
        np.testing.assert_allclose(k[0, :2], np.round(e.keypoints[0, :2]), atol=1e-4)
        errors, on_tool = tracking_errors(e, k)
        if "motion" not in extra:  # on ToolHit the fingers move rigidly with the tool: motion takes them for it
            assert on_tool.sum() >= 3, f"{e.name}: only {on_tool.sum()} of 5 tool keypoints on the true tool"
        errs.append(errors)
    errors = np.concatenate(errs)
    print(f"{extra}: mean {errors.mean():.2f} px, p95 {np.percentile(errors, 95):.2f} px over {errors.size}")
    assert errors.mean() < 4.0 and np.percentile(errors, 95) < 12.0
    manifest = json.loads((tmp_path / "out.build" / "manifest.json").read_text())
    given = dict(zip(extra[::2], extra[1::2], strict=False))
    assert manifest["tracker"] == given.get("--tracker", DEFAULT_TRACKER) and manifest["mask"] == given["--mask"]
    meta = [json.loads(x) for x in (tmp_path / "out" / "meta" / "forge_real_episodes.jsonl").read_text().splitlines()]
    # which mask each episode got (motion falls back to GrabCut's where the motion gives none)
    assert all(m["mask_source"] in ({"grabcut"} if given["--mask"] == "grabcut" else {"grabcut", "motion"}) for m in meta)
