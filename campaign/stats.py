"""Small statistics for campaign reports (pure functions, no dataframe library)."""

from __future__ import annotations

import math

#: Two-sided 95 % normal quantile, Phi^-1(0.975).
Z95 = 1.959963984540054


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion.

    Parameters
    ----------
    successes : number of successes k, 0 <= k <= n.
    n : number of trials.
    z : normal quantile (default 1.96 for 95 %).

    Returns
    -------
    (low, high) in [0, 1]; (nan, nan) when ``n == 0``.
    """
    k, n = int(successes), int(n)
    if n < 0 or k < 0 or k > n:
        raise ValueError(f"need 0 <= successes <= n, got {k} of {n}")
    if n == 0:
        return (math.nan, math.nan)
    p = k / n
    z2 = z * z
    denom = 1.0 + z2 / n
    centre = (p + z2 / (2.0 * n)) / denom
    half = z * math.sqrt(p * (1.0 - p) / n + z2 / (4.0 * n * n)) / denom
    lo = 0.0 if k == 0 else max(0.0, centre - half)
    hi = 1.0 if k == n else min(1.0, centre + half)
    return (lo, hi)


def newcombe_difference(k1: int, n1: int, k2: int, n2: int,
                        z: float = Z95) -> tuple[float, float, float]:
    """Difference of two independent binomial proportions, p1 - p2, with Newcombe's hybrid
    score interval (Newcombe 1998, method 10: from the two Wilson score intervals).

    Parameters
    ----------
    k1, n1 : successes and trials of the first sample, 0 <= k1 <= n1.
    k2, n2 : successes and trials of the second sample, 0 <= k2 <= n2.
    z : normal quantile (default 1.96 for 95 %).

    Returns
    -------
    (difference, low, high): p1 - p2 and the interval, within [-1, 1]; (nan, nan, nan) when
    either sample is empty.

    Raises
    ------
    ValueError
        For counts outside 0 <= k <= n.
    """
    l1, u1 = wilson_interval(k1, n1, z)
    l2, u2 = wilson_interval(k2, n2, z)
    if n1 == 0 or n2 == 0:
        return (math.nan, math.nan, math.nan)
    p1, p2 = k1 / n1, k2 / n2
    d = p1 - p2
    lo = d - math.sqrt((p1 - l1) ** 2 + (u2 - p2) ** 2)
    hi = d + math.sqrt((u1 - p1) ** 2 + (p2 - l2) ** 2)
    return (d, max(-1.0, lo), min(1.0, hi))


def median_interval(values, confidence: float = 0.95) -> tuple[float, float, float]:
    """Sample median with a distribution-free confidence interval from order statistics:
    [x(l), x(n - l + 1)] of the sorted sample, l the largest rank with
    P(Binomial(n, 1/2) <= l - 1) <= (1 - confidence) / 2, so the coverage is at least
    ``confidence``. Below 6 values no such rank exists at 95 %: the interval is then the
    sample's range (coverage 1 - 2^(1 - n)).

    Parameters
    ----------
    values : iterable of float, the sample (NaN values are dropped).
    confidence : float in (0, 1), the coverage (default 0.95).

    Returns
    -------
    (median, low, high); (nan, nan, nan) for an empty sample.
    """
    import numpy as np
    from scipy.stats import binom

    x = np.sort(np.asarray([float(v) for v in values], float))
    x = x[~np.isnan(x)]
    n = int(x.size)
    if n == 0:
        return (math.nan, math.nan, math.nan)
    l = int(binom.ppf((1.0 - confidence) / 2.0, n, 0.5))
    while l > 0 and binom.cdf(l - 1, n, 0.5) > (1.0 - confidence) / 2.0:
        l -= 1
    i = max(l - 1, 0)
    return (float(np.median(x)), float(x[i]), float(x[n - 1 - i]))
