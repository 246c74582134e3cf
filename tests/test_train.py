"""forge-train's in-memory dataset answers every sample exactly as LeRobot's reader does."""

import pytest
import torch
from lerobot.datasets.factory import resolve_delta_timestamps
from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata

from lerobot_forge.configuration_forge import ForgeConfig
from lerobot_policy_forge.train.memory import DatasetTooLarge, InMemoryLeRobotDataset


def assert_same(a: dict, b: dict):
    assert a.keys() == b.keys(), set(a) ^ set(b)
    for k in a:
        if isinstance(a[k], torch.Tensor):
            assert a[k].dtype == b[k].dtype and a[k].shape == b[k].shape and torch.equal(a[k], b[k]), k
        else:
            assert a[k] == b[k], k


def flip(img):  # a deterministic image transform: both readers must apply it
    return img.flip(-1)


@pytest.mark.parametrize("episodes", [None, [1]])
def test_every_sample_equals_lerobots(tiny_toolhit, episodes):
    meta = LeRobotDatasetMetadata("local/toolhit_tiny", root=tiny_toolhit)
    # history read by LeRobot's window (history_from_index off): image, state and keypoint windows, the
    # action chunk and the keypoint future, with their padding at both ends of each episode
    cfg = ForgeConfig(stage="actions", variant="fm", n_obs_steps=3, history_from_index=False, device="cpu")
    delta = resolve_delta_timestamps(cfg, meta)
    assert "observation.images.agentview" in delta and "action" in delta
    ds = LeRobotDataset("local/toolhit_tiny", root=tiny_toolhit, episodes=episodes, delta_timestamps=delta,
                        image_transforms=flip, return_uint8=True)
    mem = InMemoryLeRobotDataset(ds, progress=False)
    assert len(mem) == len(ds) and mem.meta is ds.meta and mem.num_episodes == ds.num_episodes
    pads = 0
    for i in range(len(ds)):
        a, b = ds[i], mem[i]
        assert_same(a, b)
        pads += int(a["action_is_pad"].any()) + int(a["observation.images.agentview_is_pad"].any())
    assert pads > 0  # both episode ends were exercised


def test_a_dataset_too_large_is_refused(tiny_toolhit):
    ds = LeRobotDataset("local/toolhit_tiny", root=tiny_toolhit)
    with pytest.raises(DatasetTooLarge, match="lerobot-train"):
        InMemoryLeRobotDataset(ds, max_bytes=1000, progress=False)
