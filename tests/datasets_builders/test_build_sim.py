"""forge-build-sim: MPPI demos -> LeRobotDataset v3, resumable, with keypoint futures and splits."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from forge_datasets.build_sim import BuildError, SimBuilder, group_seed, main, numpy_avx512
from forge_datasets.build_sim_cli import NUMPY_AVX512, NUMPY_SIMD_SWITCH
from forge_datasets.dataset_format import dataset_identity, future_keypoints, read_splits, split_root
from forge_datasets.mppi import REWARDS, MPPIConfig, Term
from gym_toolhit import ToolHitEnv
from lerobot_forge.spec import HORIZON, SEEN_TOOLS, TOOLS

REPO = "local/toolhit_test"
BIN = Path(sys.executable).parent


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """A seen tool (tobject) and an unseen one (book), 2 demos each: the full dataset and its splits."""
    root = tmp_path_factory.mktemp("build") / "toolhit"
    main(["--tools", "tobject,book", "--settings", "1", "--episodes", "2", "--root", str(root), "--repo-id", REPO,
          "--image-size", "64"])
    return root


def load(root, repo_id=REPO):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset(repo_id, root=root)


def column(ds, key):
    return np.stack([np.asarray(x) for x in ds.hf_dataset[key]])


def test_dataset_opens_with_declared_shapes(built):
    ds = load(built)
    assert ds.num_episodes == 4 and ds.fps == 20
    frame = ds[len(ds) - 1]
    assert frame["observation.images.agentview"].shape == (3, 64, 64)
    assert frame["observation.state"].shape == (23,)
    # flat, named vectors as LeRobot's own datasets store state (its edit tools and viewer need them)
    assert frame["observation.keypoints"].shape == (14,)
    assert ds.meta.features["observation.keypoints"]["names"][:4] == ["hit_x", "hit_y", "target_x", "target_y"]
    assert frame["observation.keypoints_visible"].shape == (7,)
    assert frame["observation.keypoints_future"].shape == (HORIZON * 14,)
    assert frame["keypoints_future_is_pad"].shape == (HORIZON,)
    assert frame["observation.environment_state"].shape == (4,)
    assert ds.meta.features["observation.environment_state"]["names"] == ["hit_x", "hit_y", "target_x", "target_y"]
    assert frame["action"].shape == (7,) and frame["task"].startswith("Strike the red target cube")
    assert int(frame["tool_index"]) == TOOLS.index("book") and int(frame["setting"]) == 1
    assert (frame["action"].abs() <= 1).all() and frame["action"][6] == 1.0  # gripper stays closed


def test_keypoints_match_the_env_and_futures_are_the_next_frames(built):
    ds = load(built)
    episodes = [json.loads(line) for line in (built / "meta" / "toolhit_episodes.jsonl").read_text().splitlines()]
    ep = episodes[3]
    assert ep["tool"] == "book"
    lo, hi = ds.meta.episodes["dataset_from_index"][3], ds.meta.episodes["dataset_to_index"][3]
    frames = [ds[i] for i in range(lo, hi)]
    actions = np.stack([f["action"].numpy() for f in frames])
    # replaying the episode's actions from its seed reproduces it, keypoints and state frame by frame
    env = ToolHitEnv("book", 1, observation_height=64, observation_width=64)
    obs, _ = env.reset(seed=ep["seed"])
    for t, f in enumerate(frames):
        np.testing.assert_allclose(f["observation.keypoints"].numpy(), obs["keypoints"].ravel(), atol=1e-5)
        np.testing.assert_allclose(f["observation.state"].numpy(), obs["agent_pos"], atol=1e-5)
        obs, _, terminated, _, info = env.step(actions[t])
    assert terminated and info["is_success"] and len(frames) == ep["length"]
    np.testing.assert_allclose(frames[0]["target_pos"].numpy(), ep["target_pos"], atol=1e-6)
    np.testing.assert_allclose(frames[0]["hit_point"].numpy(), ep["hit_point_local"], atol=1e-6)
    # keypoints_future[t] == keypoints[t+1 .. t+8], padded with the last frame at the end
    kp = np.stack([f["observation.keypoints"].numpy().reshape(7, 2) for f in frames])
    for t in (0, len(frames) - 3, len(frames) - 1):
        fut = frames[t]["observation.keypoints_future"].numpy().reshape(HORIZON, 7, 2)
        pad = frames[t]["keypoints_future_is_pad"].numpy()
        for h in range(HORIZON):
            np.testing.assert_array_equal(fut[h], kp[min(t + 1 + h, len(frames) - 1)])
            assert pad[h] == (t + 1 + h >= len(frames))
    # environment_state: the first frame's hitting and target points, on every frame of the episode
    env_state = np.stack([f["observation.environment_state"].numpy() for f in frames])
    np.testing.assert_allclose(env_state, np.tile(kp[0, :2].ravel(), (len(frames), 1)), atol=1e-5)


def test_future_keypoints_helper():
    kp = np.arange(5 * 7 * 2, dtype=np.float32).reshape(5, 7, 2)
    fut, pad = future_keypoints(kp, horizon=3)
    assert fut.shape == (5, 3, 7, 2)
    np.testing.assert_array_equal(fut[1], kp[2:5])
    np.testing.assert_array_equal(fut[3], kp[[4, 4, 4]])
    assert pad[3].tolist() == [False, True, True] and not pad[0].any()


def test_splits_and_metadata(built):
    splits = json.loads((built / "meta" / "toolhit_splits.json").read_text())
    assert splits["episode_ranges_per_tool"] == {"tobject": [0, 2], "book": [2, 4]}
    assert splits["stage1_keypoints_all_tools"] == [0, 1, 2, 3] and splits["stage2_actions_seen_tools"] == [0, 1]
    assert splits["split_datasets"]["seen"]["repo_id"] == f"{REPO}_seen"
    manifest = json.loads((built.with_name("toolhit.build") / "manifest.json").read_text())
    assert manifest["complete"] and manifest["episodes"] == 2 and manifest["mppi_threads_used"] == [2]


def test_a_build_records_what_its_bytes_depend_on_outside_its_arguments(built, tmp_path):
    """The same command gives other demonstrations under another MuJoCo release or CPU (docs/dataset.md):
    meta/forge_build.json says which, dataset_identity (what every benchmark JSON records) carries it, and
    the content hash does not depend on it."""
    import mujoco

    built_with = json.loads((built / "meta" / "forge_build.json").read_text())["built_with"]
    assert built_with["mujoco"] == mujoco.__version__ and built_with["numpy"] == np.__version__
    assert built_with["machine"] and built_with["cpu"].get("model name")
    assert built_with["numpy_avx512"] == numpy_avx512()  # the in-process build keeps this process's kernels
    identity = dataset_identity(built)
    assert identity["built_with"] == built_with
    copy = tmp_path / "copy"
    shutil.copytree(built, copy)
    build = json.loads((copy / "meta" / "forge_build.json").read_text())
    (copy / "meta" / "forge_build.json").write_text(json.dumps({**build, "built_with": {**built_with, "mujoco": "0.0"}}))
    assert dataset_identity(copy)["sha256"] == identity["sha256"]


CHILD = """
import os, sys
from forge_datasets import build_sim_cli
numpy_first = "numpy" in sys.modules
try:  # parses, imports NumPy and the builder, then stops on the bad setting
    build_sim_cli.main(["--tools", "book", "--settings", "9", "--episodes", "1", "--root", "/nonexistent/x",
                        "--repo-id", "local/x"])
except SystemExit as e:
    code = e.code
from forge_datasets.build_sim import numpy_avx512, openblas_core
print(numpy_first, code, repr(os.environ.get("NPY_DISABLE_CPU_FEATURES")), numpy_avx512())
print(repr(os.environ.get("OPENBLAS_CORETYPE")), openblas_core())
"""


def test_the_cli_turns_numpy_avx512_off_before_numpy_loads_unless_told():
    """NumPy's and OpenBLAS's AVX-512 kernels give other demonstrations than their AVX2 ones (build_sim_cli.py):
    forge-build-sim's entry point sets NumPy's switch before NumPy is first imported, so none of NumPy's runs
    (on a CPU without AVX-512 there is none to run), and holds OpenBLAS to its Haswell kernels on an x86 CPU
    with AVX2; a value the user set, even empty, is kept, and the library then runs what it would."""
    from importlib.metadata import entry_points

    from forge_datasets.build_sim import openblas_core
    from forge_datasets.build_sim_cli import OPENBLAS_AVX2, OPENBLAS_SWITCH, avx2_x86

    assert entry_points(group="console_scripts")["forge-build-sim"].value == "forge_datasets.build_sim_cli:main"
    env = {k: v for k, v in os.environ.items() if k not in (NUMPY_SIMD_SWITCH, OPENBLAS_SWITCH)}

    def child(**extra):
        out = subprocess.run([sys.executable, "-c", CHILD], env={**env, **extra}, capture_output=True, text=True)
        assert out.returncode == 0, out.stderr[-2000:]
        return out.stdout.strip().splitlines()
    numpy_line, blas_line = child()
    assert numpy_line == f"False 2 {NUMPY_AVX512!r} []"
    ours = openblas_core()  # this process: the switches unset
    if avx2_x86() and ours is not None:
        assert blas_line == f"{OPENBLAS_AVX2!r} Haswell"
    numpy_line, blas_line = child(**{NUMPY_SIMD_SWITCH: "", OPENBLAS_SWITCH: ""})
    assert numpy_line == f"False 2 '' {numpy_avx512()}" and blas_line == f"'' {ours}"


def test_openblas_is_held_only_where_its_avx2_kernels_run(tmp_path):
    from forge_datasets.build_sim_cli import avx2_x86

    cpu = tmp_path / "cpuinfo"
    cpu.write_text("processor\t: 0\nflags\t\t: fpu sse2 avx avx2 fma avx512f\n\nprocessor\t: 1\nflags\t\t: fpu\n")
    assert avx2_x86(cpu)
    cpu.write_text("processor\t: 0\nflags\t\t: fpu sse2 avx fma\n")  # no AVX2: OpenBLAS chooses
    assert not avx2_x86(cpu)
    assert not avx2_x86(tmp_path / "none")  # not Linux


def test_split_datasets_carry_only_their_tools_and_their_own_stats(built):
    """Stage 2 and the baselines train on toolhit_seen: its frames are the seen tools' and its
    meta/stats.json is computed from them alone, so no run normalises with unseen-tool data."""
    full = load(built)
    seen, unseen = load(split_root_of(built, "seen"), f"{REPO}_seen"), load(split_root_of(built, "unseen"), f"{REPO}_unseen")
    assert (seen.num_episodes, unseen.num_episodes) == (2, 2)
    tool = column(full, "tool_index").ravel()
    assert set(column(seen, "tool_index").ravel()) == {TOOLS.index("tobject")}
    assert set(column(unseen, "tool_index").ravel()) == {TOOLS.index("book")}
    sel = tool == TOOLS.index("tobject")
    for key in ("observation.state", "action", "observation.environment_state"):
        np.testing.assert_array_equal(column(seen, key), column(full, key)[sel])
        np.testing.assert_allclose(seen.meta.stats[key]["mean"], column(full, key)[sel].mean(axis=0), rtol=1e-4, atol=1e-4)
        assert not np.allclose(seen.meta.stats[key]["mean"], full.meta.stats[key]["mean"], rtol=1e-3)
    assert len(seen) == int(sel.sum()) and seen[0]["observation.images.agentview"].shape == (3, 64, 64)
    ep = [json.loads(x) for x in (split_root_of(built, "seen") / "meta" / "toolhit_episodes.jsonl").read_text().splitlines()]
    assert [e["tool"] for e in ep] == ["tobject", "tobject"] and [e["episode_index"] for e in ep] == [0, 1]


def split_root_of(root, name):
    return split_root(root, name)


def strings(obj):
    if isinstance(obj, dict):
        return [x for k, v in obj.items() for x in [k, *strings(v)]]
    if isinstance(obj, list):
        return [x for v in obj for x in strings(v)]
    return [obj] if isinstance(obj, str) else []


def test_splits_file_holds_no_absolute_path_and_reads_after_a_move(built, tmp_path):
    """meta/toolhit_splits.json names each split by repo id and folder relative to the dataset, not the
    builder's local path: the dataset and its splits read the same after a move (or a download)."""
    raw = json.loads((built / "meta" / "toolhit_splits.json").read_text())
    texts = strings(raw) + strings(json.loads((built / "meta" / "forge_build.json").read_text()))
    assert not [t for t in texts if os.path.isabs(t) or str(built.parent) in t]
    assert raw["split_datasets"]["seen"] == {"path": "../toolhit_seen", "repo_id": f"{REPO}_seen", "tools": ["tobject"]}
    splits = read_splits(built)
    assert {n: d["root"] for n, d in splits["split_datasets"].items()} == \
        {"seen": split_root_of(built, "seen"), "unseen": split_root_of(built, "unseen")}
    moved = tmp_path / "elsewhere" / "renamed"  # the splits file of a moved and renamed copy
    (moved / "meta").mkdir(parents=True)
    (moved / "meta" / "toolhit_splits.json").write_text(json.dumps({**raw, "split_datasets": {
        "seen": {**raw["split_datasets"]["seen"], "path": "../renamed_seen"}}}))
    assert read_splits(moved)["split_datasets"]["seen"]["root"] == moved.with_name("renamed_seen")


def test_an_old_splits_file_with_absolute_roots_still_reads(tmp_path):
    """Datasets built before recorded "root": the builder's absolute folder. It is read as before where it
    exists; where the datasets moved together, DIR_<split> beside DIR is found instead."""
    root, old_seen = tmp_path / "new_place" / "toolhit", tmp_path / "old_place" / "toolhit_seen"
    old_seen.mkdir(parents=True)
    (root / "meta").mkdir(parents=True)
    old = {"episode_ranges_per_tool": {"hammer": [0, 2]}, "stage1_keypoints_all_tools": [0, 1],
           "stage2_actions_seen_tools": [0, 1], "seen_tools": ["hammer"],
           "split_datasets": {"seen": {"root": str(old_seen), "repo_id": "u/toolhit_seen", "tools": ["hammer"]}}}
    (root / "meta" / "toolhit_splits.json").write_text(json.dumps(old))
    got = read_splits(root)
    assert got["split_datasets"]["seen"] == {"root": old_seen, "repo_id": "u/toolhit_seen", "tools": ["hammer"]}
    assert got["episode_ranges_per_tool"] == {"hammer": [0, 2]} and got["seen_tools"] == ["hammer"]
    old_seen.rmdir()  # the old folder is gone, the split moved with its dataset
    split_root(root, "seen").mkdir()
    assert read_splits(root)["split_datasets"]["seen"]["root"] == split_root(root, "seen")


def test_lerobot_edit_dataset_split_merge_delete_work(built, tmp_path):
    """LeRobot's own dataset tools on a forge-build-sim dataset (they crashed on the old (7, 2) and
    (8, 7, 2) features, huggingface/lerobot#2445)."""
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}

    def edit(*args):
        proc = subprocess.run([str(BIN / "lerobot-edit-dataset"), *args], cwd=tmp_path, env=env, capture_output=True,
                              text=True, timeout=600)
        assert proc.returncode == 0, proc.stderr[-3000:]

    edit("--repo_id", REPO, "--root", str(built), "--new_root", str(tmp_path / "split"), "--operation.type", "split",
         "--operation.splits", '{"a": [0, 2], "b": [1, 3]}')
    a, b = load(tmp_path / "split" / "a", f"{REPO}_a"), load(tmp_path / "split" / "b", f"{REPO}_b")
    assert (a.num_episodes, b.num_episodes) == (2, 2) and a[0]["observation.keypoints"].shape == (14,)
    edit("--new_repo_id", "local/merged", "--new_root", str(tmp_path / "merged"), "--operation.type", "merge",
         "--operation.repo_ids", f"['{REPO}_a', '{REPO}_b']",
         "--operation.roots", f"['{tmp_path / 'split' / 'a'}', '{tmp_path / 'split' / 'b'}']")
    merged = load(tmp_path / "merged", "local/merged")
    assert merged.num_episodes == 4 and len(merged) == len(load(built))
    edit("--repo_id", REPO, "--root", str(built), "--new_repo_id", "local/fewer", "--new_root", str(tmp_path / "fewer"),
         "--operation.type", "delete_episodes", "--operation.episode_indices", "[0]")
    fewer = load(tmp_path / "fewer", "local/fewer")
    assert fewer.num_episodes == 3 and fewer[len(fewer) - 1]["observation.keypoints_future"].shape == (HORIZON * 14,)


def test_rerun_of_a_complete_build_is_a_no_op(built, capsys):
    mtime = (built / "meta" / "info.json").stat().st_mtime
    main(["--tools", "tobject,book", "--settings", "1", "--episodes", "2", "--root", str(built), "--repo-id", REPO,
          "--image-size", "64"])
    assert "already complete" in capsys.readouterr().out
    assert (built / "meta" / "info.json").stat().st_mtime == mtime


def test_lerobot_baseline_trains_on_it(built, tmp_path):
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    proc = subprocess.run(  # on the seen-tool split, as the baselines train
        [str(BIN / "lerobot-train"), f"--dataset.repo_id={REPO}_seen", f"--dataset.root={split_root_of(built, 'seen')}",
         "--policy.type=act",
         "--policy.pretrained_backbone_weights=null", "--policy.chunk_size=8", "--policy.n_action_steps=8",
         "--policy.dim_model=64", "--policy.dim_feedforward=128", "--policy.n_encoder_layers=1",
         "--policy.n_decoder_layers=1", "--policy.device=cpu", "--policy.push_to_hub=false", "--batch_size=4",
         "--steps=2", "--save_freq=2", "--num_workers=0",
         f"--output_dir={tmp_path / 'train'}", "--wandb.enable=false"],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert (tmp_path / "train" / "checkpoints" / "last" / "pretrained_model" / "model.safetensors").exists()


def test_killed_build_resumes_without_loss_or_duplicates(tmp_path):
    root = tmp_path / "ds"
    cmd = [str(BIN / "forge-build-sim"), "--tools", "hammer", "--settings", "2", "--episodes", "3", "--root",
           str(root), "--repo-id", REPO, "--image-size", "32"]
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    group = tmp_path / "ds.build" / "hammer_s2"
    deadline = time.time() + 300
    while not list(group.glob("attempt_*.json")) and time.time() < deadline:
        time.sleep(0.2)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    first = sorted(p.name for p in group.glob("attempt_*.json"))
    assert first and not root.exists()
    (group / "attempt_00099.json.tmp4242").write_text("{half a fi")  # as if killed mid-write
    (tmp_path / "ds.tmp").mkdir()  # as if killed mid-assembly
    (tmp_path / "ds.tmp" / "junk").write_text("x")
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    attempts = [json.loads(p.read_text()) for p in sorted(group.glob("attempt_*.json"))]
    assert [a["attempt"] for a in attempts] == list(range(len(attempts)))  # contiguous, none redone
    assert set(first) <= {f"attempt_{a['attempt']:05d}.json" for a in attempts}
    assert len({a["seed"] for a in attempts}) == len(attempts)
    assert not (tmp_path / "ds.tmp").exists() and not list(group.glob("*.tmp*"))
    ds = load(root)
    kept = [json.loads(line) for line in (root / "meta" / "toolhit_episodes.jsonl").read_text().splitlines()]
    assert ds.num_episodes == 3 and [e["seed"] for e in kept] == [a["seed"] for a in attempts if a["success"]][:3]


def test_conflicting_and_corrupted_outputs_give_clear_errors(tmp_path, capsys):
    base = ["--tools", "book", "--settings", "1", "--repo-id", REPO, "--image-size", "32"]
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "something.txt").write_text("not a dataset")
    with pytest.raises(SystemExit) as e:
        main([*base, "--episodes", "1", "--root", str(foreign)])
    assert e.value.code == 2 and "exists and is not a finished forge-build-sim dataset" in capsys.readouterr().err

    root = tmp_path / "ds"
    b = SimBuilder(["book"], [1], 1, root, REPO, 32)
    b.work.mkdir()
    other_mppi = {**b.manifest, "mppi": {**b.manifest["mppi"], "samples": 7}, "complete": False}
    (b.work / "manifest.json").write_text(json.dumps(other_mppi))
    assert b.check_outputs() is False  # nothing was planned with it: it does not bind this run
    (b.work / "book_s1").mkdir()
    (b.work / "book_s1" / "attempt_00000.json").write_text("{trunc")
    with pytest.raises(SystemExit):
        main([*base, "--episodes", "1", "--root", str(root)])
    assert "holds a build with other mppi" in capsys.readouterr().err  # planned demos are kept: they bind it

    (b.work / "manifest.json").write_text("{not json")
    with pytest.raises(BuildError, match="corrupted; delete"):
        b.check_outputs()
    (b.work / "manifest.json").write_text(json.dumps({**b.manifest, "complete": False}))
    with pytest.raises(BuildError, match=r"corrupted attempt file .*attempt_00000.json"):
        b.plan()

    for args, msg in [(["--tools", "wrench"], "--tools: unknown ['wrench']"),
                      (["--settings", "1,7"], "--settings: unknown [7]"),
                      (["--episodes", "0"], "--episodes must be >= 1"),
                      (["--tools", "book,book"], "--tools: book given twice"),
                      (["--settings", "1,1"], "--settings: 1 given twice"),
                      (["--image-size", "4096"], "--image-size 4096: choose 16..2048 pixels"),
                      (["--root", str(foreign / "something.txt" / "ds")], "cannot write in"),
                      (["--max-attempts-factor", "nan"], "--max-attempts-factor nan: a finite number >= 1"),
                      (["--max-attempts-factor", "inf"], "--max-attempts-factor inf: a finite number >= 1")]:
        argv = [*base, "--episodes", "1", "--root", str(tmp_path / "x"), "--max-attempts-factor", "3"]
        for i in range(0, len(args), 2):
            argv[argv.index(args[i]) + 1] = args[i + 1]
        with pytest.raises(SystemExit):
            main(argv)
        assert msg in capsys.readouterr().err


def test_push_to_hub_uploads_with_a_dataset_card(built, monkeypatch):
    calls = []

    class FakeApi:
        def __getattr__(self, name):
            return lambda *a, **k: calls.append((name, a, k))

    cards = []
    monkeypatch.setattr("lerobot.datasets.lerobot_dataset.HfApi", FakeApi)
    monkeypatch.setattr("huggingface_hub.DatasetCard.push_to_hub", lambda self, **k: cards.append((str(self), k)))
    SimBuilder(["tobject", "book"], [1], 2, built, REPO, 64).push_to_hub(private=True)
    names = [c[0] for c in calls]
    assert names[:2] == ["create_repo", "upload_folder"] and names.count("create_repo") == 3  # full, seen, unseen
    assert [c[2]["repo_id"] for c in calls if c[0] == "create_repo"] == [REPO, f"{REPO}_seen", f"{REPO}_unseen"]
    assert calls[0][2]["repo_id"] == REPO and calls[0][2]["private"] is True
    assert Path(calls[1][2]["folder_path"]) == built and calls[1][2]["repo_type"] == "dataset"
    text, kwargs = cards[0]
    assert kwargs["repo_id"] == REPO
    for needle in ("ToolHit", "observation.keypoints_future", "seen tools", "FORGE", "forge", "apache-2.0"):
        assert needle in text


def test_reward_table_is_the_papers():
    assert REWARDS[1]["r_x"] == Term("d_x", 22.0, sharpness=18.0)
    assert REWARDS[3]["r_xy_prog"] == Term("delta_d_xy", 145.0, clip=0.018)
    assert REWARDS[4]["r_hit"] == Term("neg_delta_z_head", 150.0, clip=0.05)
    assert [len(REWARDS[s]) for s in (1, 2, 3, 4)] == [6, 7, 7, 7]
    t = Term("d_x", 22.0, sharpness=18.0)
    assert t(np.array(0.1)) == pytest.approx(22.0 * np.exp(-1.8))
    assert Term("delta_d_x", 120.0, clip=0.02)(np.array([0.05, -0.01])).tolist() == pytest.approx([2.4, -1.2])
    assert MPPIConfig().samples >= 8


def test_group_seeds_are_distinct_and_disjoint_from_evaluation_seeds():
    seeds = {group_seed(t, s, a) for t in TOOLS for s in (1, 2, 3) for a in range(200)}
    assert len(seeds) == 7 * 3 * 200
    # lerobot-eval seeds episodes from --seed (default 1000) upwards; benchmarks/chance_rates.py from 10^9
    assert min(seeds) >= 100_000 and max(seeds) < 1_000_000_000
    assert SEEN_TOOLS == ("hammer", "tobject", "pickaxe", "mustard")


def test_a_larger_build_adds_only_the_missing_demos_and_a_finished_one_survives_a_late_kill(tmp_path, capsys):
    """--episodes 2 after a finished --episodes 1 plans one more demo (the first is reused, same seed
    order) and rewrites the dataset; a kill between the dataset's rename and the manifest's update
    leaves a dataset the next run recognises as finished."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = tmp_path / "ds"
    base = ["--tools", "book", "--settings", "1", "--repo-id", REPO, "--image-size", "32", "--root", str(root)]
    main([*base, "--episodes", "1"])
    first = sorted((tmp_path / "ds.build" / "book_s1").glob("attempt_*.json"))
    stamp = {p: p.stat().st_mtime_ns for p in first}
    one = LeRobotDataset(REPO, root=root)
    assert one.meta.total_episodes == 1
    main([*base, "--episodes", "2"])
    assert {p: p.stat().st_mtime_ns for p in first} == stamp  # not replanned
    two = LeRobotDataset(REPO, root=root)
    assert two.meta.total_episodes == 2
    assert torch_equal(one[0]["action"], two[0]["action"])  # the same first demo
    assert not (tmp_path / "ds.old").exists() and not (tmp_path / "ds.tmp").exists()
    manifest = tmp_path / "ds.build" / "manifest.json"
    manifest.write_text(json.dumps({**json.loads(manifest.read_text()), "complete": False}))  # the late kill
    capsys.readouterr()
    main([*base, "--episodes", "2"])
    assert "is already complete" in capsys.readouterr().out
    assert json.loads(manifest.read_text())["complete"] is True


def torch_equal(a, b) -> bool:
    import torch

    return bool(torch.equal(a, b))


def test_large_images_render_beyond_the_default_framebuffer():
    from gym_toolhit import ToolHitEnv

    env = ToolHitEnv(tool="book", setting=1, observation_height=1000, observation_width=1000)
    obs, _ = env.reset(seed=0)
    assert obs["pixels"]["agentview"].shape == (1000, 1000, 3) and obs["pixels"]["agentview"].std() > 5
    env.close()
