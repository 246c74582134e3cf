"""Training augmentation of both systems: one random whole-pixel shift per sample of the image and its keypoints.

A 4M-parameter image encoder trained on 210 episodes learns to tell each one by where things are to the
pixel and recalls its recorded future (System 2's error on its own training episodes is half that on
held-out ones: docs/benchmark.md, "System 2: does it plan?"). Moving the image and every keypoint by the
same offset keeps each sample true (the scene, seen from a camera moved parallel to the image plane,
to first order) and its motion unchanged, so the displacement targets stay what they were.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F  # noqa: N812 (torch convention)
from torch import Tensor


def shift_augment(image: Tensor, keypoints: list[Tensor], max_px: int, px_scale: Tensor,
                  generator: torch.Generator | None = None) -> tuple[Tensor, list[Tensor]]:
    """image (B, C, H, W); keypoints: tensors (B, ..., 2) normalised as the policy does (px / px_scale - 1,
    x right, y down). Each sample b gets one offset (dx, dy) drawn from [-max_px, max_px]^2: its image
    content moves by it (the uncovered edge repeats the border pixels) and its keypoints with it."""
    b = image.shape[0]
    d = torch.randint(-max_px, max_px + 1, (b, 2), generator=generator).to(image.device)  # (B, 2): dx, dy px
    offset = d.to(px_scale.dtype) / px_scale  # (B, 2) normalised units
    moved = [k + offset.view(b, *([1] * (k.dim() - 2)), 2).to(k.dtype) for k in keypoints]
    return shift_image(image, d, max_px), moved


def shift_image(image: Tensor, d: Tensor, max_px: int) -> Tensor:
    """image (B, C, H, W) with sample b's content moved by d[b] = (dx, dy) whole pixels, |d| <= max_px (the
    uncovered edge repeats the border pixels)."""
    b, _, h, w = image.shape
    padded = F.pad(image, (max_px, max_px, max_px, max_px), mode="replicate")
    # new[y, x] = old[y - dy, x - dx]: the crop of the padded image starting at (max_px - dy, max_px - dx)
    rows = (max_px - d[:, 1])[:, None] + torch.arange(h, device=image.device)[None]  # (B, H)
    cols = (max_px - d[:, 0])[:, None] + torch.arange(w, device=image.device)[None]  # (B, W)
    batch = torch.arange(b, device=image.device)[:, None, None]
    shifted = padded.permute(0, 2, 3, 1)[batch, rows[:, :, None], cols[:, None, :]].permute(0, 3, 1, 2)
    return shifted.contiguous()
