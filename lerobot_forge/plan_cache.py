"""Stage 2's caches of the frozen System 2, by dataset index: its condition of each frame (the default:
a fresh plan is sampled from it on every visit, the paper's semantics at a fraction of the cost), or
whole plans reused a few times (--policy.plan_cache_reuse, an approximation kept for comparison)."""

from __future__ import annotations

import torch
from torch import Tensor


class System2ConditionCache:
    """Stage 2: the frozen System 2's condition (image and keypoint encoders, eval mode) of each frame,
    by dataset index, computed the first time the frame is seen. Each row remembers a checksum of its
    image; a frame whose image differs on a later visit (image augmentation) is recomputed, so the
    cache never changes what System 2 is conditioned on."""

    def __init__(self):
        self.cond: Tensor | None = None  # (N, cond_dim)
        self.check: Tensor | None = None  # (N,) image checksum; NaN = not computed

    @staticmethod
    def _checksum(image: Tensor) -> Tensor:
        """A weighted sum of every 31st value of each image: any augmentation (crop, colour, noise) moves it."""
        x = image.flatten(1)[:, ::31].double()
        w = torch.linspace(1.0, 2.0, x.shape[1], device=image.device, dtype=torch.float64)
        return x @ w

    @torch.no_grad()
    def get(self, index: Tensor, image: Tensor, kp_hist: Tensor, condition) -> Tensor:
        index = index.reshape(-1).long().to(image.device)
        n = int(index.max()) + 1
        check = self._checksum(image)
        if self.cond is None or len(self.cond) < n:
            grow = max(n, 2 * len(self.cond) if self.cond is not None else n)
            new_check = torch.full((grow,), float("nan"), dtype=torch.float64, device=image.device)
            new_cond = None
            if self.cond is not None:
                new_check[: len(self.check)] = self.check
                new_cond = torch.zeros(grow, self.cond.shape[1], device=image.device)
                new_cond[: len(self.cond)] = self.cond
            self.cond, self.check = new_cond, new_check
        stale = ~torch.isclose(self.check[index], check, rtol=1e-9, atol=1e-6)  # NaN: never computed
        if stale.any():
            fresh = condition(image[stale], kp_hist[stale])
            if self.cond is None:
                self.cond = torch.zeros(len(self.check), fresh.shape[1], device=image.device)
            self.cond[index[stale]] = fresh
            self.check[index[stale]] = check[stale]
        return self.cond[index]


class PlanCache:
    """--policy.plan_cache_reuse=N: System 2's plan of each frame (pixels, by dataset index) sampled once and
    then reused N more times; only the stale rows are sampled, in one batch."""

    def __init__(self, reuse: int):
        self.reuse = reuse
        self.plans: Tensor | None = None  # (N, H, K, 2)
        self.uses: Tensor | None = None  # (N,) reuses left per plan

    @torch.no_grad()
    def get(self, index: Tensor, image: Tensor, kp_hist: Tensor, sample, shape: tuple[int, ...]) -> Tensor:
        """`sample(image, kp_hist)` -> (B, *shape) plans of the stale rows."""
        index = index.reshape(-1).long().cpu()
        n = int(index.max()) + 1
        if self.plans is None or len(self.plans) < n:
            grow = max(n, 2 * len(self.plans) if self.plans is not None else n)
            plans = torch.zeros(grow, *shape, device=image.device)
            uses = torch.zeros(grow, dtype=torch.long)
            if self.plans is not None:
                plans[: len(self.plans)] = self.plans
                uses[: len(self.uses)] = self.uses
            self.plans, self.uses = plans, uses
        stale = self.uses[index] <= 0
        if stale.any():
            rows = stale.nonzero().squeeze(1).to(image.device)
            self.plans[index[stale].to(image.device)] = sample(image[rows], kp_hist[rows])
            self.uses[index[stale]] = self.reuse + 1
        self.uses[index] -= 1
        return self.plans[index.to(image.device)].clone()
