"""A LeRobotDataset held in memory: every column a tensor, every video frame decoded once.

`InMemoryLeRobotDataset(dataset)[i]` equals `dataset[i]` key for key (the same delta windows, padding
masks, uint8 frames, image transforms and task string: tests/test_train.py checks it against LeRobot's
reader); only the cost differs. LeRobot's reader answers each sample with ~10 Arrow row queries (the
action chunk, the keypoint future, the history) and a video seek, which at batch 64 keeps a loader
process busy on a core the update then lacks (2 cores here; docs/policy.md, "Training speed"). Held in memory a sample is a few tensor
indexings. The whole dataset must fit: 64 x 64 RGB frames are 12 KiB each (11k frames: 140 MB).
"""

from __future__ import annotations

import logging

import torch
from lerobot.datasets.video_utils import decode_video_frames
from torch.utils.data import Dataset
from tqdm import tqdm

MAX_BYTES = 16 * 2**30  # refuse datasets whose decoded frames and columns would exceed this


class DatasetTooLarge(ValueError):  # noqa: N818 (public name)
    pass


class InMemoryLeRobotDataset(Dataset):
    """Wraps a (possibly episode-filtered) LeRobotDataset; attributes not defined here (meta, episodes,
    num_frames, hf_dataset, ...) are the wrapped dataset's, so LeRobot's training loop uses it unchanged."""

    def __init__(self, dataset, max_bytes: int = MAX_BYTES, progress: bool = True):
        self.dataset = dataset
        reader = dataset._ensure_reader()  # LeRobot has no public accessor for the reader's settings
        if reader.hf_dataset is None:
            reader.load_and_activate()
        meta = dataset.meta
        self._delta = reader.delta_indices or {}
        self._transforms = reader._image_transforms
        self._video_keys = list(meta.video_keys)
        if meta.depth_keys:
            raise ValueError("forge-train holds RGB frames in memory; depth videos are not supported: use lerobot-train")
        hf = reader.hf_dataset
        n = len(hf)
        frame_bytes = sum(3 * meta.features[k]["shape"][0] * meta.features[k]["shape"][1] for k in self._video_keys)
        if n * frame_bytes > max_bytes:
            raise DatasetTooLarge(
                f"the dataset's {n} frames need {n * frame_bytes / 2**30:.1f} GiB decoded (limit "
                f"{max_bytes / 2**30:.0f} GiB): train it with lerobot-train, or select fewer --dataset.episodes")
        # non-video columns, in the reader's own torch format (hf_transform_to_torch)
        rows = hf[0:n]  # one read, transformed as the reader's rows are
        self._columns: dict[str, torch.Tensor] = {}
        self._strings: dict[str, list] = {}
        for key, values in rows.items():
            if isinstance(values[0], torch.Tensor):
                self._columns[key] = torch.stack(values)
            else:
                self._strings[key] = list(values)
        self._abs = self._columns["index"].long()
        self._pos = {int(a): i for i, a in enumerate(self._abs.tolist())}  # absolute index -> row
        ep = self._columns["episode_index"].long()
        self._ep_start = torch.tensor([meta.episodes[int(e)]["dataset_from_index"] for e in ep.tolist()])
        self._ep_end = torch.tensor([meta.episodes[int(e)]["dataset_to_index"] for e in ep.tolist()])
        self._tasks = [meta.tasks.iloc[int(t)].name for t in self._columns["task_index"].tolist()]
        self._frames = {key: self._decode(key, reader, ep, progress) for key in self._video_keys}

    def _decode(self, key: str, reader, ep: torch.Tensor, progress: bool) -> torch.Tensor:
        """(N, 3, H, W) uint8: each episode's frames decoded in one call, at the rows' timestamps."""
        meta = self.dataset.meta
        h, w = meta.features[key]["shape"][:2]
        out = torch.empty((len(ep), 3, h, w), dtype=torch.uint8)
        ts = self._columns["timestamp"]
        episodes = sorted(set(ep.tolist()))
        for e in tqdm(episodes, desc=f"decoding {key}", disable=not progress, leave=False):
            rows = (ep == e).nonzero().flatten()
            info = meta.episodes[e]
            shifted = [info[f"videos/{key}/from_timestamp"] + float(t) for t in ts[rows].tolist()]
            frames = decode_video_frames(reader.root / meta.get_video_file_path(e, key), shifted,
                                         reader._tolerance_s, reader._video_backend, return_uint8=True)
            out[rows] = frames.reshape(len(rows), 3, h, w)
        logging.info(f"{key}: {len(ep)} frames held in memory ({out.numel() / 2**20:.0f} MiB)")
        return out

    def __len__(self) -> int:
        return len(self._abs)

    def __getattr__(self, name):
        if name == "dataset":  # not yet set (unpickling): no recursion
            raise AttributeError(name)
        return getattr(self.dataset, name)

    def __getitem__(self, idx: int) -> dict:
        idx = int(idx)
        item = {key: col[idx] for key, col in self._columns.items()}
        for key, col in self._strings.items():
            item[key] = col[idx]
        if self._delta:
            a, start, end = int(self._abs[idx]), int(self._ep_start[idx]), int(self._ep_end[idx])
            for key, deltas in self._delta.items():
                wanted = [a + d for d in deltas]
                rows = [self._pos[max(start, min(end - 1, q))] for q in wanted]
                item[f"{key}_is_pad"] = torch.BoolTensor([(q < start) | (q >= end) for q in wanted])
                if key in self._frames:
                    item[key] = self._frames[key][rows]
                elif key in self._columns:
                    item[key] = self._columns[key][rows]
        for key, frames in self._frames.items():
            if key not in self._delta:
                item[key] = frames[idx]
        if self._transforms is not None:
            for key in self._video_keys:
                item[key] = self._transforms(item[key])
        item["task"] = self._tasks[idx]
        return item
