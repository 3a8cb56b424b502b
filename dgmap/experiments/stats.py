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
    that a discordant pair goes either way with chance 1/2. Concordant pairs carry no weight.

    Exact for any number of pairs: the binomial tail is summed in integers and divided once
    (Python's integer division is correctly rounded, where ``2.0 ** n`` overflows at n = 1024);
    a p-value below the smallest float comes out 0.0."""
    if only_a < 0 or only_b < 0:
        raise ValueError(f"exact_paired needs counts of at least 0, got {only_a} and {only_b}")
    n = only_a + only_b
    k = min(only_a, only_b)
    if 2 * k >= n:                                           # the tails overlap: p = 1
        return 1.0
    term = tail = 1                                          # C(n, 0)
    for i in range(k):                                       # C(n, i + 1) from C(n, i)
        term = term * (n - i) // (i + 1)
        tail += term
    return min(1.0, 2 * tail / (1 << n))


def holm(pvalues) -> list[float]:
    """Holm-Bonferroni adjusted p-values of ``pvalues`` (m tests, one family), in their order:
    the i-th smallest is multiplied by m - i (i from 0), each at least the one before it in
    that order (step-down, so the adjusted values keep the raw ones' order) and at most 1.
    Rejecting where an adjusted p-value is at most alpha controls the family-wise error rate
    at alpha, whatever the tests' dependence (Holm 1979)."""
    p = [float(v) for v in pvalues]
    if any(not 0.0 <= v <= 1.0 for v in p):
        raise ValueError(f"holm needs p-values in [0, 1], got {p}")
    m = len(p)
    out = [0.0] * m
    running = 0.0
    for rank, i in enumerate(sorted(range(m), key=lambda j: p[j])):
        running = max(running, min(1.0, (m - rank) * p[i]))
        out[i] = running
    return out
