"""Scores of fixes against an independent truth: accuracy, and whether the sigmas hold.

Inputs are matched series (one row per epoch, truth and fix at the same UTC time) in local
east/north/up metres (:func:`enu_series` puts geodetic series there with
:class:`~markovgps.core.frames.LocalFrame`). NaN marks what an epoch lacks (a 2-D fix has
no height, a raw fix no sigma); each figure uses the epochs that have what it needs.

Per axis a (east, north, up), with e_k = fix_k - truth_k and the fix's claimed 1-sigma s_k:

* RMS_a = sqrt(mean(e_k^2)); horizontal RMS_h = sqrt(mean(e_E^2 + e_N^2));
* the horizontal error d_k = |(e_E, e_N)|: its 50/95/99th percentiles (linear
  interpolation between order statistics, numpy's default) and its largest value, with the
  epoch's time;
* NEES_a = mean(e_k^2 / s_k^2), 1 for honest sigmas;
* coverage: the share of epochs with e_k^2 / s_k^2 <= chi2_1(p) for p = 0.68 and 0.95, and
  horizontally d_k^T C_k^-1 d_k <= chi2_2(p) with C_k the 2x2 east/north covariance
  (the east-north covariance taken as 0 where it is not given).

The baseline for a static antenna is the running mean of the raw fixes,
m_k = (1/k) sum_{j <= k} z_j per axis (:func:`running_mean`), scored like a fix.

"Never worse than raw" (issue 9): each per-axis RMS and the horizontal 95th percentile of
the served fix at most ``ratio`` (1.05) times the raw fix's, and its worst horizontal error
at most the raw fix's plus ``worst_margin_m`` (0.5 m): the margin replaces the ratio for the
worst epoch (:func:`never_worse`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .chi2 import chi2_quantile
from .errors import ModelError
from .frames import LocalFrame

FloatArray = NDArray[np.float64]

AXES = ("east", "north", "up")
COVERAGE_PROBABILITIES = (0.68, 0.95)
NEVER_WORSE_RATIO = 1.05
NEVER_WORSE_WORST_MARGIN_M = 0.5

Triple = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class Score:
    """The scores of one fix series against the truth (metres; NaN where no epoch had
    what a figure needs; the NEES and coverage members are None without sigmas).

    ``coverage_enu[i]`` and ``coverage_h[i]`` are the shares of epochs inside the region of
    probability ``COVERAGE_PROBABILITIES[i]``. ``matched`` counts the epochs with a truth and
    a horizontal fix, ``unmatched`` the fix epochs without a truth (given by the caller).
    """

    matched: int
    unmatched: int
    rms_enu_m: Triple
    rms_h_m: float
    bias_enu_m: Triple
    h_p50_m: float
    h_p95_m: float
    h_p99_m: float
    h_worst_m: float
    worst_time_s: float | None
    nees_enu: Triple | None
    coverage_enu: tuple[Triple, Triple] | None
    coverage_h: tuple[float, float] | None


@dataclass(frozen=True, slots=True)
class Check:
    """One criterion: ``value`` compared with ``limit`` (``ok``: value <= limit, or within
    [low, limit] when ``low`` is given)."""

    name: str
    value: float
    limit: float
    low: float | None = None

    @property
    def ok(self) -> bool:
        if not (math.isfinite(self.value) and math.isfinite(self.limit)):
            return False
        return self.value <= self.limit and (self.low is None or self.value >= self.low)


@dataclass(frozen=True, slots=True)
class Verdict:
    """A set of checks; ``ok`` when every one holds."""

    checks: tuple[Check, ...]

    @property
    def ok(self) -> bool:
        return all(c.ok for c in self.checks)

    @property
    def failed(self) -> tuple[Check, ...]:
        return tuple(c for c in self.checks if not c.ok)


def _as_matrix(values: ArrayLike, name: str, rows: int | None = None) -> FloatArray:
    a = np.asarray(values, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3 or (rows is not None and a.shape[0] != rows):
        want = "(T, 3)" if rows is None else f"({rows}, 3)"
        raise ModelError(f"{name}: expected shape {want}, got {a.shape}")
    return a


def _rms(values: FloatArray) -> float:
    finite = values[np.isfinite(values)]
    return float(np.sqrt(np.mean(finite * finite))) if finite.size else math.nan


def score(
    time_s: ArrayLike,
    truth_enu_m: ArrayLike,
    fix_enu_m: ArrayLike,
    sigma_enu_m: ArrayLike | None = None,
    cov_en_m2: ArrayLike | None = None,
    *,
    unmatched: int = 0,
) -> Score:
    """The scores of ``fix_enu_m`` (T, 3) against ``truth_enu_m`` (T, 3) at ``time_s`` (T,).

    ``sigma_enu_m`` (T, 3) is the fix's claimed 1-sigma per axis and ``cov_en_m2`` (T,) its
    east-north covariance (m^2); see the module docstring for every figure.
    """
    t = np.asarray(time_s, dtype=np.float64)
    truth = _as_matrix(truth_enu_m, "truth_enu_m")
    T = truth.shape[0]
    fix = _as_matrix(fix_enu_m, "fix_enu_m", T)
    if t.shape != (T,):
        raise ModelError(f"time_s: expected shape ({T},), got {t.shape}")
    err = fix - truth
    horizontal = np.isfinite(err[:, 0]) & np.isfinite(err[:, 1])
    d_h = np.hypot(err[horizontal, 0], err[horizontal, 1])
    matched = int(horizontal.sum())
    if d_h.size:
        p50, p95, p99 = (float(v) for v in np.percentile(d_h, (50.0, 95.0, 99.0)))
        worst_at = int(np.argmax(d_h))
        worst = float(d_h[worst_at])
        worst_time: float | None = float(t[horizontal][worst_at])
        rms_h = float(np.sqrt(np.mean(d_h * d_h)))
    else:
        p50 = p95 = p99 = worst = rms_h = math.nan
        worst_time = None
    rms = tuple(_rms(err[:, i]) for i in range(3))
    bias = tuple(
        float(np.mean(col[np.isfinite(col)])) if np.isfinite(col).any() else math.nan
        for col in err.T
    )
    nees: Triple | None = None
    coverage: tuple[Triple, Triple] | None = None
    coverage_h: tuple[float, float] | None = None
    if sigma_enu_m is not None:
        sigma = _as_matrix(sigma_enu_m, "sigma_enu_m", T)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio2 = np.square(err / sigma)
        usable = np.isfinite(ratio2)
        nees = _triple(
            float(np.mean(ratio2[usable[:, i], i])) if usable[:, i].any() else math.nan
            for i in range(3)
        )
        coverage = _coverage_per_axis(ratio2, usable)
        cov = np.zeros(T) if cov_en_m2 is None else np.asarray(cov_en_m2, dtype=np.float64)
        if cov.shape != (T,):
            raise ModelError(f"cov_en_m2: expected shape ({T},), got {cov.shape}")
        coverage_h = _coverage_horizontal(err, sigma, np.nan_to_num(cov))
    return Score(
        matched=matched,
        unmatched=int(unmatched),
        rms_enu_m=_triple(rms),
        rms_h_m=rms_h,
        bias_enu_m=_triple(bias),
        h_p50_m=p50,
        h_p95_m=p95,
        h_p99_m=p99,
        h_worst_m=worst,
        worst_time_s=worst_time,
        nees_enu=nees,
        coverage_enu=coverage,
        coverage_h=coverage_h,
    )


def _triple(values: object) -> Triple:
    a, b, c = (float(v) for v in values)  # type: ignore[attr-defined]
    return (a, b, c)


def _coverage_per_axis(ratio2: FloatArray, usable: NDArray[np.bool_]) -> tuple[Triple, Triple]:
    shares: list[Triple] = []
    for p in COVERAGE_PROBABILITIES:
        limit = chi2_quantile(p, 1)
        shares.append(
            _triple(
                float(np.mean(ratio2[usable[:, i], i] <= limit)) if usable[:, i].any() else math.nan
                for i in range(3)
            )
        )
    return shares[0], shares[1]


def _coverage_horizontal(
    err: FloatArray, sigma: FloatArray, cov_en: FloatArray
) -> tuple[float, float]:
    """Shares of epochs with d^T C^-1 d <= chi2_2(p), C = [[s_E^2, c], [c, s_N^2]]."""
    ve, vn = sigma[:, 0] ** 2, sigma[:, 1] ** 2
    det = ve * vn - cov_en * cov_en
    e, n = err[:, 0], err[:, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        m2 = (vn * e * e - 2.0 * cov_en * e * n + ve * n * n) / det
    usable = np.isfinite(m2) & (det > 0.0)
    if not usable.any():
        return (math.nan, math.nan)
    a, b = (float(np.mean(m2[usable] <= chi2_quantile(p, 2))) for p in COVERAGE_PROBABILITIES)
    return (a, b)


def running_mean(fix_enu_m: ArrayLike) -> FloatArray:
    """Per axis the mean of the finite fixes up to and including each epoch (T, 3);
    NaN before an axis's first finite fix."""
    fix = _as_matrix(fix_enu_m, "fix_enu_m")
    finite = np.isfinite(fix)
    sums = np.cumsum(np.where(finite, fix, 0.0), axis=0)
    counts = np.cumsum(finite, axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(counts > 0, sums / np.maximum(counts, 1), math.nan)


def enu_series(
    frame: LocalFrame, lat_deg: ArrayLike, lon_deg: ArrayLike, alt_hae_m: ArrayLike
) -> FloatArray:
    """Geodetic positions (T,) each as (T, 3) east/north/up metres in ``frame``.

    Errors are differences of such series in one frame: the frame's rotation differs from
    the local one by 1e-4 rad per km of distance from its origin, so an error of 100 m is
    off by 1 cm 1 km away.
    """
    e, n, u = frame.to_enu(lat_deg, lon_deg, alt_hae_m)
    return np.column_stack((e, n, u))


def never_worse(
    served: Score,
    raw: Score,
    *,
    ratio: float = NEVER_WORSE_RATIO,
    worst_margin_m: float = NEVER_WORSE_WORST_MARGIN_M,
) -> Verdict:
    """Issue 9's "never worse than raw": per-axis RMS and horizontal p95 at most ``ratio``
    times raw's, the worst horizontal error at most raw's + ``worst_margin_m``. An axis the
    raw fix lacks (no height) is not checked."""
    checks = [
        Check(f"rms_{axis}", s, ratio * r)
        for axis, s, r in zip(AXES, served.rms_enu_m, raw.rms_enu_m, strict=True)
        if math.isfinite(r)
    ]
    checks.append(Check("h_p95", served.h_p95_m, ratio * raw.h_p95_m))
    checks.append(Check("h_worst", served.h_worst_m, raw.h_worst_m + worst_margin_m))
    return Verdict(tuple(checks))
