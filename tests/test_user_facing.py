"""What a user sees: a quiet build, the dataset in rerun with FORGE's keypoints, the citation."""

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

BIN = Path(sys.executable).parent
REPO_ROOT = Path(__file__).resolve().parents[1]
TQDM_BAR = re.compile(r"\d+%\|")

# runs a console script on a machine where torchcodec is installed but FFmpeg's shared libraries are not
# (torchcodec's import raises its "Could not load libtorchcodec" RuntimeError with the loading traceback)
NO_FFMPEG = """
import importlib.abc, importlib.machinery, runpy, sys
class NoFFmpeg(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    def find_spec(self, name, path=None, target=None):
        if name == "torchcodec" or name.startswith("torchcodec."):
            return importlib.machinery.ModuleSpec(name, self)
    def create_module(self, spec):
        raise RuntimeError("Could not load libtorchcodec. Likely causes:\\n" + "\\n".join(
            f"  traceback line {i}" for i in range(110)))
    def exec_module(self, module):
        pass
sys.meta_path.insert(0, NoFFmpeg())
script = sys.argv[1]
sys.argv = sys.argv[1:]
runpy.run_path(script, run_name="__main__")
"""


def printed_lines(text: str) -> list[str]:
    """The lines a terminal keeps, tqdm's redrawn bars left out."""
    return [ln for ln in text.splitlines() if ln.strip() and not TQDM_BAR.search(ln)]


def test_a_two_episode_build_prints_at_most_20_lines(tmp_path):
    cmd = [sys.executable, "-c", NO_FFMPEG, str(BIN / "forge-build-sim"), "--tools", "book", "--settings", "1",
           "--episodes", "2", "--root", str(tmp_path / "ds"), "--repo-id", "local/ds", "--image-size", "32"]
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    lines = printed_lines(r.stdout) + printed_lines(r.stderr)
    assert len(lines) <= 20, "\n".join(lines)
    # the torchcodec traceback is one line, once, saying how to get the faster decoder
    tc = [ln for ln in lines if "torchcodec" in ln]
    assert len(tc) == 1 and "install FFmpeg" in tc[0], tc
    noise = ("traceback line", "Svt[info]", "moov atom")
    assert not any(n in ln for n in noise for ln in lines) and not any(ln.lstrip().startswith("Map") for ln in lines)
    # FFmpeg prints its faststart line inside tqdm's bars (left out of `lines`): none in the raw output either
    assert "moov atom" not in r.stdout + r.stderr
    assert (tmp_path / "ds" / "meta" / "info.json").exists()


def test_verbose_brings_the_libraries_logs_back(monkeypatch):
    import logging

    from forge_datasets import quiet

    logger = logging.getLogger("lerobot.utils.import_utils")
    records = []
    handler = logging.Handler()
    handler.emit = lambda rec: records.append(rec.getMessage())
    logger.addHandler(handler)
    monkeypatch.setattr(quiet._TorchcodecOnce, "said", False)
    try:
        monkeypatch.delenv("SVT_LOG", raising=False)
        monkeypatch.setattr(quiet, "_USER_SVT_LOG", None)
        quiet.quiet(verbose=True)
        assert quiet.os.environ["SVT_LOG"] == "3"
        msg = "Could not load libtorchcodec\n...\n'torchcodec' is installed but cannot be loaded. Falling back to 'pyav'"
        logger.warning(msg)
        quiet.quiet(verbose=False)
        assert quiet.os.environ["SVT_LOG"] == "1"
        logger.warning(msg)
        logger.warning(msg)
    finally:
        logger.removeHandler(handler)
    assert records == [msg, quiet.TORCHCODEC_LINE]


def test_setuptools_metadata_declares_the_scene_files():
    import tomllib

    cfg = tomllib.loads((REPO_ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert "gym_toolhit.xmls" in cfg["packages"] and cfg["package-data"]["gym_toolhit.xmls"] == ["*.xml"]
    # every package-data folder is a declared package: setuptools' "absent from packages" warning stays away
    assert set(cfg["package-data"]) <= set(cfg["packages"])
    assert (REPO_ROOT / "lerobot_forge" / "templates" / "forge_modelcard_template.md").exists()
    assert sorted(p.name for p in (REPO_ROOT / "envs" / "xmls").glob("*.xml")) == ["panda.xml", "scene.xml"]


def read_rrd(path: Path) -> dict:
    """{entity path: [record batches]} of a saved rerun recording."""
    from rerun.experimental import RrdReader

    out: dict = {}
    for chunk in RrdReader(str(path)).store().stream().to_chunks():
        out.setdefault(str(chunk.entity_path), []).append(chunk.to_record_batch())
    return out


@pytest.mark.slow
def test_forge_dataset_viz_saves_the_keypoints_over_the_image(tiny_toolhit, tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    r = subprocess.run([str(BIN / "forge-dataset-viz"), "--repo-id", "local/toolhit_tiny", "--root", str(tiny_toolhit),
                        "--episode-index", "1", "--save", "--output-dir", str(tmp_path)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]
    rrd = tmp_path / "local_toolhit_tiny_episode_1.rrd"
    assert rrd.exists() and not list(tmp_path.glob("*.tmp"))
    entities = read_rrd(rrd)
    cam = "/observation.images.agentview"
    for e in (cam, f"{cam}/keypoints", f"{cam}/future", f"{cam}/initial", "/state", "/action", "/keypoints/hit/x"):
        assert e in entities, (e, sorted(entities))
    ds = LeRobotDataset("local/toolhit_tiny", root=tiny_toolhit, episodes=[1])
    batches = entities[f"{cam}/keypoints"]
    assert sum(b.num_rows for b in batches) == ds.num_frames
    first = batches[0]
    frame0 = int(first.column("frame_index")[0].as_py())
    row = ds[frame0]
    kp = row["observation.keypoints"].numpy().reshape(7, 2)
    vis = row["observation.keypoints_visible"].numpy() > 0.5
    np.testing.assert_allclose(np.array(first.column("Points2D:positions")[0].as_py()), kp[vis], atol=1e-4)
    names = ["hit", "target", "tool0", "tool1", "tool2", "tool3", "tool4"]
    assert first.column("Points2D:labels")[0].as_py() == [n for n, v in zip(names, vis, strict=False) if v]


@pytest.mark.slow
def test_lerobot_dataset_viz_runs_on_our_dataset_with_state_names(tmp_path):
    """The viz extra makes LeRobot's own viewer work; the state has its names (not state_0..22)."""
    from forge_datasets.build_sim import SimBuilder
    from gym_toolhit.toolhit import STATE_NAMES

    root = tmp_path / "ds"
    b = SimBuilder(["scoop"], [1], 1, root, "local/ds", image_size=32)
    b.plan()
    b.assemble()
    info = json.loads((root / "meta" / "info.json").read_text())
    assert info["features"]["observation.state"]["names"] == list(STATE_NAMES)
    r = subprocess.run([str(BIN / "lerobot-dataset-viz"), "--repo-id", "local/ds", "--root", str(root),
                        "--episode-index", "0", "--save", "1", "--output-dir", str(tmp_path / "viz"), "--mode", "local"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]
    entities = read_rrd(tmp_path / "viz" / "local_ds_episode_0.rrd")
    assert "/observation.images.agentview" in entities and "/state" in entities


def test_the_readme_cites_the_paper_as_the_package_does():
    from lerobot_forge.citation import BIBTEX

    readme = (REPO_ROOT / "README.md").read_text()
    assert BIBTEX in readme and "../shared" not in readme
    assert (REPO_ROOT / "LICENSE").read_text().lstrip().startswith("Apache License")
    assert "Version 2.0" in (REPO_ROOT / "LICENSE").read_text()
