"""Chi-square quantiles for the innovation gate, without scipy.stats.

scipy.stats costs tens of megabytes of resident memory, more than the whole
filter; the gate needs the quantile for 1..6 degrees of freedom only, which the
closed-form CDF of an integer-dof chi-square gives by bisection.
"""

from __future__ import annotations

import math
from functools import lru_cache


def chi2_cdf(x: float, dof: int) -> float:
    """P(X <= x) for X ~ chi-square with integer ``dof`` >= 1 (closed form)."""
    if x <= 0.0:
        return 0.0
    if dof % 2 == 0:
        # 1 - exp(-x/2) sum_{k < dof/2} (x/2)^k / k!
        half = 0.5 * x
        term = 1.0
        total = 1.0
        for k in range(1, dof // 2):
            term *= half / k
            total += term
        return 1.0 - math.exp(-half) * total
    # odd: erf(sqrt(x/2)) - sqrt(2x/pi) exp(-x/2) sum over the half-integer series
    s = math.sqrt(0.5 * x)
    cdf = math.erf(s)
    term = math.sqrt(2.0 * x / math.pi) * math.exp(-0.5 * x)
    for k in range(1, (dof + 1) // 2):
        cdf -= term
        term *= x / (2 * k + 1)
    return cdf


@lru_cache(maxsize=64)
def chi2_quantile(probability: float, dof: int) -> float:
    """The x with chi2_cdf(x, dof) = probability (bisection to 1e-12 relative)."""
    if not 0.0 < probability < 1.0:
        raise ValueError(f"probability must be in (0, 1), got {probability!r}")
    lo, hi = 0.0, max(1.0, 2.0 * dof)
    while chi2_cdf(hi, dof) < probability:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if chi2_cdf(mid, dof) < probability:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-12 * hi:
            break
    return 0.5 * (lo + hi)
