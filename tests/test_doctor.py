"""A referee from outside the project: lerobot-doctor (the "Doctor" tab of LeRobot's dataset visualizer,
a PyPI package that does not import lerobot) on a forge-build-sim dataset and a forge-convert-real one.

Its checks are named "metadata", "temporal", "actions", "videos", "consistency" (and more: statistics,
episodes, training, anomalies, portability, per_episode, which judge the data's distribution and are
not required here). Each gives PASS, WARN or FAIL; a WARN is not accepted either."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("lerobot_doctor", reason="lerobot-doctor is in the test extra: pip install -e '.[test]'")

from lerobot_doctor.dataset_loader import load_dataset  # noqa: E402
from lerobot_doctor.runner import Severity, run_checks  # noqa: E402

# lerobot-doctor's names: Metadata & Format Compliance, Temporal Consistency, Action Quality,
# Video Integrity, Feature Consistency
REQUIRED = ["metadata", "temporal", "actions", "videos", "consistency"]
DOCTOR = Path(sys.executable).parent / "lerobot-doctor"


def doctor(root: Path, checks=REQUIRED) -> dict:
    """{check key: (severity, [non-PASS messages])} for the dataset at `root` (local, no Hub)."""
    report = run_checks(load_dataset(str(root)), checks=list(checks))
    return {key: (r.severity, [f"{m.severity.value}: {m.message}" for m in r.messages if m.severity != Severity.PASS])
            for key, r in zip(checks, report.results, strict=True)}


def assert_all_pass(root: Path) -> None:
    results = doctor(root)
    bad = {key: (sev.value, msgs) for key, (sev, msgs) in results.items() if sev != Severity.PASS}
    assert not bad, f"lerobot-doctor on {root}: {json.dumps(bad, indent=1)}"


@pytest.fixture(scope="module")
def converted_real(tmp_path_factory):
    """Two scripted ToolHit episodes rendered, written as a robomimic HDF5 recording (a real robot's
    file, as far as the converter knows) and converted by forge-convert-real."""
    from forge_datasets.convert_real import main
    from forge_datasets.export_sim import export, record_episodes

    tmp = tmp_path_factory.mktemp("doctor_real")
    episodes = record_episodes(["hammer", "book"], [1], 1, 64, hit_near={"hammer": (-0.05, -0.016), "book": (0.06, -0.205)})
    inp = tmp / "demos.hdf5"
    ann = export("hdf5", inp, episodes, tool_clicks=1)
    root = tmp / "franka_doctor"
    main(["--input", str(inp), "--format", "hdf5", "--annotations", str(ann), "--root", str(root),
          "--repo-id", "local/franka_doctor"])
    return root


def test_a_built_sim_dataset_passes_the_doctor(tiny_toolhit):
    assert_all_pass(tiny_toolhit)


def test_a_converted_real_dataset_passes_the_doctor(converted_real):
    assert_all_pass(converted_real)


def _rewrite_data(root: Path, edit) -> None:
    import pyarrow.parquet as pq

    for path in sorted((root / "data").rglob("*.parquet")):
        table = pq.read_table(path)
        pq.write_table(edit(table), path)


def _break_timestamps(table):
    import numpy as np
    import pyarrow as pa

    ts = table.column("timestamp").to_numpy().copy()
    ts[3] = ts[2]  # a frame stamped twice (a duplicated / non-monotonic timestamp)
    return table.set_column(table.column_names.index("timestamp"), "timestamp", pa.array(ts.astype(np.float32)))


def _nan_action(table):
    import numpy as np
    import pyarrow as pa

    actions = np.stack(table.column("action").to_numpy(zero_copy_only=False)).astype(np.float32)
    actions[5, 0] = np.nan
    col = pa.array(list(actions), type=table.schema.field("action").type)
    return table.set_column(table.column_names.index("action"), "action", col)


def _short_state_in_a_second_file(root: Path) -> None:
    """The last episode moved to its own data file, with one observation.state dimension fewer."""
    import numpy as np
    import pyarrow as pa
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    path = root / "data" / "chunk-000" / "file-000.parquet"
    table = pq.read_table(path)
    last = pc.max(table.column("episode_index")).as_py()
    keep, moved = (table.filter(pc.not_equal(table.column("episode_index"), last)),
                   table.filter(pc.equal(table.column("episode_index"), last)))
    state = np.stack(moved.column("observation.state").to_numpy(zero_copy_only=False))[:, :-1]
    moved = moved.set_column(moved.column_names.index("observation.state"), "observation.state",
                             pa.FixedSizeListArray.from_arrays(pa.array(state.ravel()), state.shape[1]))
    pq.write_table(keep, path)
    pq.write_table(moved, path.with_name("file-001.parquet"))


def _delete_videos(root: Path) -> None:
    for mp4 in (root / "videos").rglob("*.mp4"):
        mp4.unlink()


BREAKS = {
    "videos": _delete_videos,
    "temporal": lambda root: _rewrite_data(root, _break_timestamps),
    "actions": lambda root: _rewrite_data(root, _nan_action),
    "consistency": _short_state_in_a_second_file,
    "metadata": lambda root: (root / "meta" / "info.json").write_text(json.dumps(
        {**json.loads((root / "meta" / "info.json").read_text()), "total_episodes": 3})),
}


@pytest.mark.parametrize("check", list(BREAKS))
def test_the_doctor_catches_a_broken_copy(check, tiny_toolhit, tmp_path):
    """The referee is awake: a copy broken in one way is not PASS in that check, and the CLI's CI mode
    exits 1 where the break is a FAIL."""
    root = tmp_path / "broken"
    shutil.copytree(tiny_toolhit, root)
    BREAKS[check](root)
    severity, messages = doctor(root)[check]
    assert severity != Severity.PASS, f"{check}: lerobot-doctor did not notice"
    if check == "videos":
        assert severity == Severity.FAIL and any("missing" in m for m in messages), messages
        out = subprocess.run([str(DOCTOR), "check", str(root), "--ci", "--checks", ",".join(REQUIRED)],
                             capture_output=True, text=True)
        assert out.returncode == 1, out.stderr
        report = json.loads(out.stdout)
        assert report["overall_severity"] == "FAIL", report
