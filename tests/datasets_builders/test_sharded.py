"""forge-build-sim --shards: shards on datatrove, combined by LeRobot's aggregate_datasets, equal the serial build."""

import json

import numpy as np
import pytest

from forge_datasets.build_sim import BuildError, SimBuilder
from forge_datasets.dataset_format import split_root
from forge_datasets.sharded import build_sharded, combine, shard_root, shard_tools

TOOLS = ["hammer", "book"]  # one seen and one unseen tool: both split datasets exist


def test_shards_are_contiguous_blocks_of_tools():
    assert shard_tools(list("abcdefg"), 2) == [list("abcd"), list("efg")]
    assert shard_tools(list("abc"), 5) == [["a"], ["b"], ["c"]]
    assert sum(shard_tools(list("abcdefg"), 3), []) == list("abcdefg")


def same_dataset(a, b):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    assert (a / "meta" / "toolhit_episodes.jsonl").read_text() == (b / "meta" / "toolhit_episodes.jsonl").read_text()
    ia, ib = (json.loads((d / "meta" / "info.json").read_text()) for d in (a, b))
    for k in ("total_episodes", "total_frames", "features", "fps", "robot_type"):
        assert ia[k] == ib[k], k
    da, db = LeRobotDataset("local/t", root=a), LeRobotDataset("local/t", root=b)
    for c in da.hf_dataset.column_names:
        np.testing.assert_array_equal(np.asarray(da.hf_dataset[c]), np.asarray(db.hf_dataset[c]), err_msg=c)
    for ep in range(ia["total_episodes"]):  # the first and last frame of every episode, decoded
        lo, hi = da.meta.episodes["dataset_from_index"][ep], da.meta.episodes["dataset_to_index"][ep] - 1
        for i in (lo, hi):
            np.testing.assert_array_equal(da[i]["observation.images.agentview"].numpy(),
                                          db[i]["observation.images.agentview"].numpy())


@pytest.mark.slow
def test_a_sharded_build_equals_the_serial_one_episode_for_episode(tmp_path):
    serial = SimBuilder(TOOLS, [1], 1, tmp_path / "serial", "local/t", image_size=32)
    serial.plan()
    serial.assemble()
    sharded = SimBuilder(TOOLS, [1], 1, tmp_path / "sharded", "local/t", image_size=32)
    build_sharded(sharded, shards=2, workers=2, keep_shards=True)
    same_dataset(serial.root, sharded.root)
    for split in ("seen", "unseen"):
        same_dataset(split_root(serial.root, split), split_root(sharded.root, split))
    sa, sb = (json.loads((d / "meta" / "toolhit_splits.json").read_text()) for d in (serial.root, sharded.root))
    for d, name in ((sa, "serial"), (sb, "sharded")):
        for split, v in d["split_datasets"].items():
            assert v.pop("path") == f"../{name}_{split}"  # relative to the dataset: no local absolute path
    assert sa == sb
    assert sharded.check_outputs()  # the combined build is complete: a rerun does nothing

    # per-tool builds merged by forge-merge keep forge-build-sim's meta files (the split recipe)
    from forge_datasets.merge import merge

    merged = tmp_path / "merged"
    assert merge([shard_root(sharded.root, 0), shard_root(sharded.root, 1)], merged, "local/t")["toolhit_meta"] == "written"
    assert (merged / "meta" / "toolhit_episodes.jsonl").read_text() == \
        (serial.root / "meta" / "toolhit_episodes.jsonl").read_text()
    ms = json.loads((merged / "meta" / "toolhit_splits.json").read_text())
    sources = json.loads((merged / "meta" / "forge_merge.json").read_text())["sources"]
    assert [s["path"] for s in sources] == ["../sharded.shards/shard_000", "../sharded.shards/shard_001"]
    assert [s["repo_id"] for s in sources] == ["local/t", "local/t"]
    for k in ("episode_ranges_per_tool", "stage1_keypoints_all_tools", "stage2_actions_seen_tools", "seen_tools"):
        assert ms[k] == sa[k], k

    # overlapping shards are refused, and leave nothing behind
    again = SimBuilder(TOOLS, [1], 1, tmp_path / "twice", "local/t", image_size=32)
    with pytest.raises(BuildError, match="overlapping"):
        combine([shard_root(sharded.root, 0), shard_root(sharded.root, 0)], again)
    assert not again.root.exists() and not again.tmp.exists()
