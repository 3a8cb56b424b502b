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


def hypergeometric_pmf(pool: int, marked: int, drawn: int) -> "np.ndarray":
    """``(drawn + 1,)``: the chance of k = 0..drawn marked items among ``drawn`` taken at random,
    without replacement, from ``pool`` items of which ``marked`` are marked."""
    import numpy as np

    total = math.comb(pool, drawn)
    return np.array([math.comb(marked, k) * math.comb(pool - marked, drawn - k) / total
                     for k in range(drawn + 1)])


def hypergeometric_sum_pmf(pools, marked, drawn: int) -> "np.ndarray":
    """The exact distribution of the total number of marked items when ``drawn`` are taken at
    random from each of S pools independently: ``pools`` ``(S,)`` pool sizes, ``marked`` ``(S,)``
    marked items in each. ``(S * drawn + 1,)``, the chance of each total (a convolution of the S
    hypergeometric distributions; a pool whose items are all or none marked only shifts it)."""
    import numpy as np

    pmf, shift = np.ones(1), 0
    cache: dict = {}
    for p, m in zip(np.asarray(pools, dtype=int), np.asarray(marked, dtype=int)):
        if m <= 0 or m >= p:
            shift += drawn if m >= p else 0
            continue
        key = (int(p), int(m))
        if key not in cache:
            cache[key] = hypergeometric_pmf(int(p), int(m), drawn)
        pmf = np.convolve(pmf, cache[key])
    out = np.zeros(len(np.asarray(pools)) * drawn + 1)
    out[shift:shift + len(pmf)] = pmf
    return out


def random_pick_p(observed: int, pools, marked, drawn: int) -> float:
    """Two-sided exact p-value of ``observed`` marked items in total among a rule's ``drawn``
    picks from each pool, under the null that the rule picks at random
    (:func:`hypergeometric_sum_pmf`): twice the smaller tail at ``observed``, at most 1. The null
    is the right one for a pick of ``drawn`` of each pool (a random pick is *not* above and below
    its expectation equally often); the test is exact, so at most conservative."""
    pmf = hypergeometric_sum_pmf(pools, marked, drawn)
    observed = int(observed)
    lower, upper = float(pmf[:observed + 1].sum()), float(pmf[observed:].sum())
    return min(1.0, 2.0 * min(lower, upper))


def cluster_bootstrap(values, clusters, rng, draws: int = 2000,
                      level: float = 0.95) -> tuple[float, float]:
    """Percentile interval (95% by default) of the mean of ``values`` ``(S,)``, resampling whole
    clusters (``clusters`` ``(S,)``, e.g. the task each state comes from) with replacement:
    states of one task are not independent draws, tasks are. ``rng``: a numpy Generator. NaNs
    when there are no values."""
    import numpy as np

    values = np.asarray(values, dtype=float)
    if len(values) == 0:
        return (float("nan"), float("nan"))
    _, which = np.unique(np.asarray(clusters), return_inverse=True)
    sums = np.bincount(which, weights=values)
    counts = np.bincount(which).astype(float)
    pick = rng.integers(0, len(sums), (draws, len(sums)))
    means = sums[pick].sum(1) / counts[pick].sum(1)
    tail = (1.0 - level) / 2
    return float(np.quantile(means, tail)), float(np.quantile(means, 1.0 - tail))
