"""`--tracker cotracker`: the paper's tracker, CoTracker3, from a local torch-hub copy (optional)."""

from __future__ import annotations

import numpy as np

from .base import ModelLoadError


class CoTracker:
    """CoTracker3 (offline) from a local torch-hub copy of facebookresearch/co-tracker; the weights
    must already be in torch's hub cache (~/.cache/torch/hub/checkpoints). Licence: CC BY-NC 4.0,
    research and non-commercial use only."""

    def __init__(self, hub_dir: str, device: str = "cpu"):
        import torch

        self.torch, self.device = torch, device
        try:
            self.model = torch.hub.load(hub_dir, "cotracker3_offline", source="local").to(device).eval()
        except Exception as e:  # noqa: BLE001 - a missing clone, import or checkpoint: all "fix the setup"
            raise ModelLoadError(f"--tracker cotracker: could not load CoTracker3 from {hub_dir} ({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}); clone "
                              f"facebookresearch/co-tracker there, pip install 'lerobot_policy_forge[cotracker]' "
                              f"and put scaled_offline.pth in torch's hub cache") from None

    def track(self, frames: np.ndarray, points: np.ndarray, tool_mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        torch = self.torch
        video = torch.from_numpy(frames).permute(0, 3, 1, 2)[None].float().to(self.device)
        queries = torch.zeros(1, len(points), 3, device=self.device)
        queries[0, :, 1:] = torch.from_numpy(np.asarray(points, np.float32) - 0.5)  # query frame 0
        with torch.no_grad():
            tracks, vis = self.model(video, queries=queries)
        return tracks[0].cpu().numpy() + 0.5, vis[0].cpu().numpy().astype(np.float32)
