"""95 % intervals for success rates (every rate this project reports carries one)."""

from __future__ import annotations

import math


def wilson(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson score interval (95 % by default) of a binomial rate; (0, 1) for n = 0."""
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def rate(successes: int, n: int) -> dict:
    lo, hi = wilson(successes, n)
    return {"successes": successes, "n": n, "rate": successes / n if n else float("nan"), "ci95": [lo, hi]}


def fmt(successes: int, n: int) -> str:
    lo, hi = wilson(successes, n)
    return f"{successes}/{n} = {successes / max(n, 1):.2f} [{lo:.2f}, {hi:.2f}]"


def one_sided_p(k1: int, n1: int, k2: int, n2: int) -> float:
    """p-value of the one-sided two-proportion z-test (pooled) that rate 1 exceeds rate 2; 1.0 when
    either n is 0 or both rates are 0 or 1 (no variance)."""
    if n1 == 0 or n2 == 0:
        return 1.0
    pooled = (k1 + k2) / (n1 + n2)
    se = math.sqrt(pooled * (1 - pooled) * (1 / n1 + 1 / n2))
    if se == 0:
        return 1.0
    z = (k1 / n1 - k2 / n2) / se
    return 0.5 * math.erfc(z / math.sqrt(2))


def sign_test_p(wins: int, losses: int) -> float:
    """Exact one-sided sign test: P(at least `wins` of `wins + losses` fair coin flips), ties left out."""
    n = wins + losses
    return sum(math.comb(n, k) for k in range(wins, n + 1)) / 2 ** n if n else 1.0
