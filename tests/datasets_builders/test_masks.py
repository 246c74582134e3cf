"""The first-frame tool masks of forge-convert-real (forge_datasets.tracking.masks): `--mask auto`'s choice."""

import numpy as np

import forge_datasets.tracking.masks as masks


def test_auto_takes_the_motion_mask_when_grabcuts_is_a_speck(monkeypatch):
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from test_online_keypoints import leaving_and_returning

    frames, hits, target, mask = leaving_and_returning(16)
    speck = np.zeros(mask.shape, bool)
    speck[58:60, 50:52] = True  # 4 pixels at the hitting point: what GrabCut gives on a finger tip
    monkeypatch.setattr(masks, "grabcut_mask", lambda *a, **k: speck)
    m, which = masks.auto_mask(frames, hits[0], target)
    assert which == "motion" and m.sum() >= masks.MIN_MASK_PIXELS and (m & mask).sum() > 0.5 * mask.sum()
