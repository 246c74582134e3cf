"""What the tracking modules share: the keypoint rows they track and the error of an optional model.

The rows come from `lerobot_forge.spec` ([hitting point, target point, 5 tool keypoints]); nothing here
imports the simulator."""

from __future__ import annotations

import numpy as np

from lerobot_forge.spec import N_KEYPOINTS, TARGET

# hitting point + 5 tool keypoints: all on the rigid tool
TOOL_GROUP = tuple(i for i in range(N_KEYPOINTS) if i != TARGET)  # (0, 2, 3, 4, 5, 6)

__all__ = ["TARGET", "TOOL_GROUP", "ModelLoadError"]


class ModelLoadError(RuntimeError):
    """An optional model (SAM2, CoTracker) is missing or could not be loaded; the message says why."""


def to_index(px: np.ndarray) -> tuple[int, int]:
    """pixel position (x, y) -> (row, col) of the pixel containing it"""
    return int(np.clip(np.floor(px[1]), 0, 1e9)), int(np.clip(np.floor(px[0]), 0, 1e9))


def disk(shape, centre: np.ndarray, radius: float) -> np.ndarray:
    ys, xs = np.mgrid[: shape[0], : shape[1]]
    return (xs + 0.5 - centre[0]) ** 2 + (ys + 0.5 - centre[1]) ** 2 <= radius**2
