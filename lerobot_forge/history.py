"""The state and keypoint history of a training sample, read from the dataset's own table by its index.

LeRobot windows every `observation.*` key alike (`observation_delta_indices`), so a history of 8
makes its loader decode 8 video frames per sample although FORGE conditions on the current image
only: on 2 cores that tripled a stage-1 step (docs/policy.md, "Loading"). With
`--policy.history_from_index=true` (the default) the policy asks LeRobot for no observation window
and builds the window itself from the training dataset's parquet files (the low-dimensional columns
only, a few MB), by each sample's `index`: the same frames LeRobot's window holds, the episode's first
frame repeated before its start as LeRobot pads, and the state normalised with the dataset's
statistics as LeRobot's normaliser does (checked against the sample's own, normalised, current row).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import Tensor

MEAN_STD_EPS = 1e-8  # LeRobot's NormalizerProcessorStep eps


def episode_starts(episode: np.ndarray) -> np.ndarray:
    """For frames in dataset order with their episode indices, the row where each frame's episode starts."""
    start = np.zeros(len(episode), dtype=np.int64)
    new = np.r_[True, episode[1:] != episode[:-1]]
    start[new] = np.flatnonzero(new)
    return np.maximum.accumulate(start)


class HistoryTable:
    """keys' values of every frame of a LeRobotDataset, and windows of the last `n_obs` frames by index."""

    def __init__(self, root: str | Path, keys: list[str], n_obs: int, stats: dict | None = None,
                 normalize: tuple[str, ...] = ()):
        import pyarrow.parquet as pq

        files = sorted((Path(root) / "data").glob("**/*.parquet"))
        if not files:
            raise FileNotFoundError(f"{root} has no data/**/*.parquet: is it a LeRobotDataset root?")
        cols = ["index", "episode_index", *keys]
        tables = [pq.read_table(f, columns=cols) for f in files]
        index = np.concatenate([t.column("index").to_numpy() for t in tables]).astype(np.int64)
        episode = np.concatenate([t.column("episode_index").to_numpy() for t in tables]).astype(np.int64)
        order = np.argsort(index, kind="stable")
        index, episode = index[order], episode[order]
        self.n_obs = n_obs
        self.values: dict[str, Tensor] = {}
        for k in keys:
            v = np.concatenate([np.stack(t.column(k).to_numpy(zero_copy_only=False)) for t in tables])[order]
            v = torch.from_numpy(v.astype(np.float32))
            if k in normalize:
                mean, std = (torch.as_tensor(np.asarray(stats[k][s]), dtype=torch.float32) for s in ("mean", "std"))
                v = (v - mean) / (std + MEAN_STD_EPS)
            self.values[k] = v
        # row of each global index, and the row where its episode starts
        self.row_of = torch.full((int(index.max()) + 1,), -1, dtype=torch.long)
        self.row_of[torch.from_numpy(index)] = torch.arange(len(index))
        self.start = torch.from_numpy(episode_starts(episode))

    def window(self, key: str, index: Tensor) -> Tensor:
        """(B, n_obs, ...) the frames index - n_obs + 1 .. index of `key`, clamped at the episode start."""
        idx = index.reshape(-1).long().cpu()
        if int(idx.max()) >= len(self.row_of) or bool((self.row_of[idx] < 0).any()):
            raise KeyError("a batch index is not in the training dataset the history table was read from")
        rows = self.row_of[idx]
        back = torch.arange(self.n_obs - 1, -1, -1)
        win = torch.maximum(rows[:, None] - back[None], self.start[rows][:, None])
        return self.values[key][win]
