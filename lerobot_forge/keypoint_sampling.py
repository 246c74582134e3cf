"""How FORGE picks its 5 tool keypoints (Appx. A.1): farthest point sampling on the tool mask's
pixels, seeded at the hitting point. The simulator's exact keypoints (`gym_toolhit.keypoints`) and
the real-data tracker (`forge_datasets.tracking`) both choose with this one function. NumPy only."""

from __future__ import annotations

import numpy as np


def farthest_point_sampling(candidates: np.ndarray, seed: np.ndarray, n: int) -> np.ndarray:
    """Indices of `n` points of `candidates` (M, 2) chosen by farthest point sampling, the first
    chosen being the one farthest from `seed` (2,) (the hitting point, as in the paper, Appx. A.1)."""
    if len(candidates) < n:
        raise ValueError(f"need at least {n} mask pixels for farthest point sampling, got {len(candidates)}")
    dist = np.linalg.norm(candidates - seed, axis=1)
    chosen: list[int] = []
    for _ in range(n):
        i = int(np.argmax(dist))
        chosen.append(i)
        dist = np.minimum(dist, np.linalg.norm(candidates - candidates[i], axis=1))
    return np.array(chosen)
