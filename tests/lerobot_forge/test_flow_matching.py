"""The flow-matching loss and sampler against hand-computed values: X^tau = tau X + (1 - tau) eps, the target
velocity X - eps, tau = 0 is noise and tau = 1 data (Eq. 1-2), and an integration of the exact velocity field
of one data point lands on it."""

import pytest
import torch

from lerobot_forge.flow_matching import flow_matching_loss, integrate


def draws(seed: int, b: int, shape: tuple[int, ...]):
    """The loss's own draws, in its order: tau (B,), then eps (B, ...)."""
    g = torch.Generator().manual_seed(seed)
    return torch.rand(b, generator=g), torch.randn((b, *shape), generator=g)


def test_the_loss_is_the_error_of_the_velocity_at_the_interpolant_against_data_minus_noise():
    target = torch.tensor([[[1.0, -2.0], [0.5, 3.0]], [[-1.0, 0.0], [2.0, 2.0]]])  # (B=2, 2, 2)
    seen = {}

    def velocity(x, tau):
        seen["x"], seen["tau"] = x.clone(), tau.clone()
        return 0.5 * x + tau.view(-1, 1, 1)

    loss = flow_matching_loss(velocity, target, generator=torch.Generator().manual_seed(7))
    tau, eps = draws(7, 2, (2, 2))
    t = tau.view(-1, 1, 1)
    x_tau = t * target + (1 - t) * eps
    torch.testing.assert_close(seen["x"], x_tau)
    torch.testing.assert_close(seen["tau"], tau)
    expected = ((0.5 * x_tau + t - (target - eps)) ** 2).mean()
    torch.testing.assert_close(loss, expected)
    swapped = (1 - t) * target + t * eps  # the other convention gives another loss
    assert not torch.allclose(((0.5 * swapped + t - (target - eps)) ** 2).mean(), expected)


def test_the_mask_and_the_per_sample_reduction():
    target = torch.arange(12, dtype=torch.float32).view(2, 3, 2)
    mask = torch.tensor([[1.0, 1.0, 0.0], [1.0, 0.0, 0.0]]).view(2, 3, 1)
    velocity = lambda x, tau: torch.zeros_like(x)  # noqa: E731
    per = flow_matching_loss(velocity, target, mask, torch.Generator().manual_seed(3), reduction="none")
    _, eps = draws(3, 2, (3, 2))
    err = (target - eps) ** 2
    torch.testing.assert_close(per, torch.stack([err[0, :2].mean(), err[1, :1].mean()]))
    mean = flow_matching_loss(velocity, target, mask, torch.Generator().manual_seed(3))
    torch.testing.assert_close(mean, (err * mask).sum() / (mask.expand_as(err).sum()))
    with pytest.raises(ValueError, match="reduction"):
        flow_matching_loss(velocity, target, reduction="sum")


@pytest.mark.parametrize("method", ["euler", "midpoint"])
def test_integrating_the_exact_velocity_of_one_point_reaches_it_from_noise(method):
    point = torch.tensor([[2.0, -1.0, 0.5]])
    # the flow of a single data point X: u(x, tau) = (X - x) / (1 - tau), straight lines from noise to X
    exact = lambda x, tau: (point - x) / (1 - tau).clamp_min(1e-6).view(-1, 1)  # noqa: E731
    noise = torch.randn(1, 3, generator=torch.Generator().manual_seed(0))
    out = integrate(exact, (1, 3), steps=4, method=method, noise=noise)
    torch.testing.assert_close(out, point)
