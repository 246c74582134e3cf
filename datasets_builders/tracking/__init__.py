"""FORGE's keypoints from a video alone (paper Appx. A.1): tool mask -> 5 tool keypoints by farthest
point sampling seeded at the hitting point -> all 7 points tracked through the episode.

Offline defaults, no weights: the tool mask by OpenCV GrabCut seeded at the annotated hitting point
(or a mask the user supplies), tracking by pyramidal Lucas-Kanade with a forward-backward check.
The paper's models are optional: SAM2 for the mask (`pip install .[sam2]`, a local checkpoint) and
CoTracker for tracking (a local torch-hub copy; its licence is CC BY-NC 4.0, non-commercial).

Pixels everywhere: `(x, y)`, x right, y down, the centre of the top-left pixel at (0.5, 0.5), as
ToolHit's `observation.keypoints`.

Modules: `masks` (the first-frame tool mask), `sampling` (its 5 tool keypoints), `lk` and `rigid` (the
offline trackers and their online, frame-by-frame loops), `target` (the target point), `cotracker`
(optional) and `online` (the per-frame keypoint processor step a robot runs). None imports the simulator.
"""

from .base import TARGET, TOOL_GROUP, ModelLoadError
from .cotracker import CoTracker
from .lk import LKConfig, LKTracker, OnlineLK
from .masks import (
    MASKS,
    MIN_MASK_PIXELS,
    Sam2Masker,
    auto_mask,
    grabcut_mask,
    make_mask,
    motion_mask,
    static_fraction,
    static_pixels,
)
from .rigid import LocalRigidTracker, OnlineLocal
from .sampling import tool_keypoints
from .target import TargetMatcher

# forge-convert-real --tracker: the offline trackers (CoTracker aside), by name
TRACKERS = {"lk": LKTracker, "local": LocalRigidTracker}
DEFAULT_TRACKER = "local"  # benchmarks/tracking_offscene.py and tracking_accuracy.py, docs/real_data.md


def make_tracker(name: str, **kw):
    return TRACKERS[name](**kw)


__all__ = ["TARGET", "TOOL_GROUP", "ModelLoadError", "CoTracker", "LKConfig", "LKTracker", "OnlineLK", "MASKS",
           "MIN_MASK_PIXELS", "Sam2Masker", "auto_mask", "grabcut_mask", "make_mask", "motion_mask", "static_fraction",
           "static_pixels", "LocalRigidTracker", "OnlineLocal", "tool_keypoints", "TargetMatcher",
           "TRACKERS", "DEFAULT_TRACKER", "make_tracker"]
