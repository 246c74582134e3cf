"""The ground truth the tracking benchmarks measure against (forge_datasets.export_sim.rigid_point_tracks, used
by benchmarks/tracking_accuracy.py on ToolHit and benchmarks/tracking_offscene.py on robosuite recordings)."""

import numpy as np
import pytest

from forge_datasets.export_sim import record_episodes, rigid_point_tracks


@pytest.fixture(scope="module")
def episodes():
    return record_episodes(["hammer", "book"], [1], 1, 96)


def test_a_first_frame_pixel_fixed_on_the_tool_follows_the_simulators_own_projection(episodes):
    """The tool pixel next to the hitting point, unprojected with the rendered depth, fixed on the tool body and
    projected again, stays where the simulator projects the hitting point (within the pixel-size offset)."""
    for e in episodes:
        ys, xs = np.nonzero(e.tool_mask)
        pixels = np.stack([xs + 0.5, ys + 0.5], axis=1)
        p = pixels[np.argmin(np.linalg.norm(pixels - e.keypoints[0, 0], axis=1))]
        poses = np.stack(e.tool_pose)
        tracks, visible = rigid_point_tracks(p[None], np.stack(e.depth), e.camera, poses[:, None, :3, 3],
                                             poses[:, None, :3, :3], np.zeros(1, int))
        seen = visible[:, 0] & (e.visible[:, 0] > 0)
        assert seen.mean() > 0.5, e.name
        err = np.linalg.norm(tracks[:, 0] - e.keypoints[:, 0], axis=-1)[seen]
        travel = np.linalg.norm(e.keypoints[seen, 0] - e.keypoints[0, 0], axis=-1).max()
        assert travel > 5, f"{e.name}: the hitting point barely moves ({travel:.1f} px); the check would say nothing"
        assert err.mean() < 1.2 and err.max() < 3.0, (e.name, err.mean(), err.max())
        # the same pixel on another body (none: a static one) stays put
        still, _ = rigid_point_tracks(p[None], np.stack(e.depth), e.camera, np.zeros((len(poses), 1, 3)),
                                      np.tile(np.eye(3), (len(poses), 1, 1, 1)), np.zeros(1, int))
        np.testing.assert_allclose(still[:, 0], np.tile(p, (len(poses), 1)), atol=1e-3)
