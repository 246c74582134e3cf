"""The conditional flow-matching core shared by System 2 (keypoints) and System 1 (actions).

Paper convention (Eq. 2 and 5): X^tau = tau * X + (1 - tau) * eps, eps ~ N(0, I), tau ~ U(0, 1); the
network u(X^tau, tau | c) regresses the velocity X - eps; sampling integrates dX/dtau = u from
tau = 0 (noise) to tau = 1 (data).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
from torch import Tensor, nn

Velocity = Callable[[Tensor, Tensor], Tensor]  # (x_tau (B, ...), tau (B,)) -> velocity like x_tau


def flow_matching_loss(velocity: Velocity, target: Tensor, mask: Tensor | None = None,
                       generator: torch.Generator | None = None, reduction: str = "mean") -> Tensor:
    """||u(X^tau, tau) - (X - eps)||^2, averaged over the unmasked elements: a scalar, or with
    reduction="none" one value per sample (B,) (LeRobot's per-sample weighting).

    target: (B, ...) clean samples X; mask: broadcastable to target, 1 where the loss counts."""
    if reduction not in ("mean", "none"):
        raise ValueError(f"reduction={reduction!r}: choose 'mean' or 'none'")
    b = target.shape[0]
    tau = torch.rand(b, device=target.device, generator=generator)
    eps = torch.randn(target.shape, device=target.device, generator=generator)
    t = tau.view(b, *([1] * (target.dim() - 1)))
    x_tau = t * target + (1.0 - t) * eps
    err = (velocity(x_tau, tau) - (target - eps)) ** 2
    mask = torch.ones_like(err) if mask is None else mask.expand_as(err).to(err.dtype)
    if reduction == "none":
        return (err * mask).flatten(1).sum(1) / mask.flatten(1).sum(1).clamp_min(1.0)
    return (err * mask).sum() / mask.sum().clamp_min(1.0)


@torch.no_grad()
def integrate(velocity: Velocity, shape: tuple[int, ...], steps: int, method: str = "euler",
              device: torch.device | str = "cpu", generator: torch.Generator | None = None,
              noise: Tensor | None = None) -> Tensor:
    """Sample by integrating the velocity field from tau = 0 to 1 in `steps` Euler or midpoint steps."""
    x = torch.randn(shape, device=device, generator=generator) if noise is None else noise.clone()
    b, dt = shape[0], 1.0 / steps
    for i in range(steps):
        tau = torch.full((b,), i * dt, device=device)
        v = velocity(x, tau)
        if method == "midpoint":
            v = velocity(x + 0.5 * dt * v, tau + 0.5 * dt)
        x = x + dt * v
    return x


class TimeEmbedding(nn.Module):
    """Sinusoidal embedding of tau in [0, 1] followed by an MLP: (B,) -> (B, dim)."""

    def __init__(self, dim: int):
        super().__init__()
        self.dim = dim
        self.mlp = nn.Sequential(nn.Linear(dim, dim), nn.SiLU(), nn.Linear(dim, dim))

    def forward(self, tau: Tensor) -> Tensor:
        half = self.dim // 2
        freqs = torch.exp(-math.log(1000.0) * torch.arange(half, device=tau.device) / max(half - 1, 1))
        ang = 1000.0 * tau[:, None] * freqs[None]
        return self.mlp(torch.cat([ang.sin(), ang.cos()], dim=-1))


class ResidualBlock(nn.Module):
    """LayerNorm -> FiLM by the condition -> MLP, with a skip connection."""

    def __init__(self, dim: int, cond_dim: int):
        super().__init__()
        self.norm = nn.LayerNorm(dim)
        self.film = nn.Linear(cond_dim, 2 * dim)
        self.mlp = nn.Sequential(nn.Linear(dim, 2 * dim), nn.SiLU(), nn.Linear(2 * dim, dim))

    def forward(self, x: Tensor, cond: Tensor) -> Tensor:
        scale, shift = self.film(cond).chunk(2, dim=-1)
        return x + self.mlp(self.norm(x) * (1 + scale) + shift)


class VelocityMLP(nn.Module):
    """u(x_tau, tau | cond): flattens x_tau (B, *sample_shape), conditions every block on [cond, emb(tau)]."""

    def __init__(self, sample_shape: tuple[int, ...], cond_dim: int, hidden: int, blocks: int, time_dim: int):
        super().__init__()
        self.sample_shape = tuple(sample_shape)
        n = math.prod(sample_shape)
        self.time = TimeEmbedding(time_dim)
        self.inp = nn.Linear(n, hidden)
        self.blocks = nn.ModuleList(ResidualBlock(hidden, cond_dim + time_dim) for _ in range(blocks))
        self.out = nn.Sequential(nn.LayerNorm(hidden), nn.Linear(hidden, n))
        nn.init.zeros_(self.out[1].weight)
        nn.init.zeros_(self.out[1].bias)

    def forward(self, x_tau: Tensor, tau: Tensor, cond: Tensor) -> Tensor:
        b = x_tau.shape[0]
        c = torch.cat([cond, self.time(tau)], dim=-1)
        h = self.inp(x_tau.reshape(b, -1))
        for block in self.blocks:
            h = block(h, c)
        return self.out(h).view(b, *self.sample_shape)
