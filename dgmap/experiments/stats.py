"""Small statistics for reporting success rates."""

from __future__ import annotations

import math


def wilson(successes: int, trials: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval (95% by default) of a success rate."""
    if trials <= 0:
        return (0.0, 1.0)
    p = successes / trials
    denom = 1 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def exact_paired(only_a: int, only_b: int) -> float:
    """Two-sided exact test of paired successes (McNemar's, exact): the p-value of ``only_a``
    episodes that only A solved against ``only_b`` that only B solved, under the hypothesis
    that a discordant pair goes either way with chance 1/2. Concordant pairs carry no weight."""
    n = only_a + only_b
    if n == 0:
        return 1.0
    k = min(only_a, only_b)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2.0 ** n
    return min(1.0, 2.0 * tail)
