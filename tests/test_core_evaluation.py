"""Scoring of matched series (core/evaluation.py) on series whose scores are known exactly."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import chi2, norm

from markovgps.core.errors import ModelError
from markovgps.core.evaluation import (
    COVERAGE_PROBABILITIES,
    enu_series,
    never_worse,
    running_mean,
    score,
)
from markovgps.core.frames import LocalFrame

T = 200


def _times(n: int = T) -> np.ndarray:
    return 1.0e9 + np.arange(n, dtype=np.float64)


def test_rms_and_horizontal_figures_of_a_3_4_5_error() -> None:
    signs = np.where(np.arange(T) % 2 == 0, 1.0, -1.0)
    truth = np.column_stack((np.full(T, 10.0), np.full(T, -5.0), np.full(T, 2.0)))
    err = np.column_stack((3.0 * signs, 4.0 * signs, 12.0 * signs))
    s = score(_times(), truth, truth + err)
    assert s.rms_enu_m == pytest.approx((3.0, 4.0, 12.0), rel=1e-12)
    assert s.rms_h_m == pytest.approx(5.0, rel=1e-12)
    assert (s.h_p50_m, s.h_p95_m, s.h_p99_m, s.h_worst_m) == pytest.approx((5.0,) * 4, rel=1e-12)
    assert s.bias_enu_m == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    assert s.matched == T and s.unmatched == 0
    assert s.nees_enu is None and s.coverage_enu is None and s.coverage_h is None


def test_percentiles_and_the_worst_epoch_of_a_ramp() -> None:
    n = 100
    d = np.arange(1.0, n + 1.0)  # horizontal errors 1..100, in a shuffled order
    order = np.random.default_rng(3).permutation(n)
    err = np.column_stack((d[order], np.zeros(n), np.zeros(n)))
    t = _times(n)
    s = score(t, np.zeros((n, 3)), err, unmatched=7)
    # linear interpolation between order statistics: index (n - 1) q
    assert s.h_p50_m == pytest.approx(50.5, rel=1e-12)
    assert s.h_p95_m == pytest.approx(95.05, rel=1e-12)
    assert s.h_p99_m == pytest.approx(99.01, rel=1e-12)
    assert s.h_worst_m == 100.0
    assert s.worst_time_s == t[int(np.argmax(d[order]))]
    assert s.rms_h_m == pytest.approx(math.sqrt(np.mean(d * d)), rel=1e-12)
    assert s.unmatched == 7


def test_nan_epochs_are_left_out_per_figure() -> None:
    err = np.column_stack((np.full(4, 2.0), np.full(4, 0.0), [1.0, math.nan, 3.0, math.nan]))
    err[3, 0] = math.nan  # no horizontal fix at epoch 3
    s = score(_times(4), np.zeros((4, 3)), err)
    assert s.matched == 3
    assert s.rms_enu_m[0] == pytest.approx(2.0)
    assert s.rms_enu_m[2] == pytest.approx(math.sqrt(5.0))


def test_nees_of_errors_twice_the_sigma() -> None:
    err = np.column_stack((np.full(T, 2.0), np.full(T, -1.0), np.full(T, 0.5)))
    sigma = np.column_stack((np.ones(T), np.full(T, 2.0), np.full(T, 0.25)))
    s = score(_times(), np.zeros((T, 3)), err, sigma)
    assert s.nees_enu == pytest.approx((4.0, 0.25, 4.0), rel=1e-12)
    assert s.coverage_enu is not None
    inside68, inside95 = s.coverage_enu
    # |e|/s = 2, 0.5, 2: outside both regions (1.96 < 2), inside both, outside both
    assert inside68 == (0.0, 1.0, 0.0) and inside95 == (0.0, 1.0, 0.0)


def test_coverage_of_errors_at_the_normal_quantiles() -> None:
    """Errors placed at the quantiles (k + 1/2)/T of N(0, s^2): exactly the share p of them
    lies inside the p region, to within one epoch (1/T)."""
    q = (np.arange(T) + 0.5) / T
    sigma_m = np.array([0.5, 2.0, 7.0])
    err = norm.ppf(q)[:, None] * sigma_m
    s = score(_times(), np.zeros((T, 3)), err, np.tile(sigma_m, (T, 1)))
    assert s.coverage_enu is not None
    for p, shares in zip(COVERAGE_PROBABILITIES, s.coverage_enu, strict=True):
        assert shares == pytest.approx((p, p, p), abs=1.0 / T)
    assert s.nees_enu == pytest.approx((1.0, 1.0, 1.0), abs=0.03)  # the quadrature of z^2


def test_horizontal_coverage_uses_the_east_north_covariance() -> None:
    """C = [[4, 3], [3, 4]]: along (1, 1) the variance is 7, along (1, -1) it is 1. The same
    error length r = 2 is inside the 95 % region (r^2/7 = 0.57) along (1, 1) and outside it
    along (1, -1) (r^2/1 = 4 < 5.99, but outside the 68 % one: 4 > 2.28), r = 3 along (1, -1)
    is outside both (9 > 5.99)."""
    u = np.array([1.0, 1.0]) / math.sqrt(2.0)
    v = np.array([1.0, -1.0]) / math.sqrt(2.0)
    errs = np.array([2.0 * u, 2.0 * v, 3.0 * v])
    err = np.column_stack((errs, np.zeros(3)))
    sigma = np.tile([2.0, 2.0, 1.0], (3, 1))
    s = score(_times(3), np.zeros((3, 3)), err, sigma, np.full(3, 3.0))
    assert chi2.ppf(0.68, 2) < 4.0 < chi2.ppf(0.95, 2)
    assert s.coverage_h == pytest.approx((1.0 / 3.0, 2.0 / 3.0))
    # without the covariance all three have r^2/4 = 1, 1, 2.25: inside 68 % (2.28) each
    plain = score(_times(3), np.zeros((3, 3)), err, sigma)
    assert plain.coverage_h == pytest.approx((1.0, 1.0))


def test_running_mean_skips_missing_fixes() -> None:
    fix = np.column_stack((np.arange(1.0, 6.0), [math.nan, 2.0, math.nan, 4.0, 6.0], np.zeros(5)))
    m = running_mean(fix)
    assert m[:, 0] == pytest.approx([1.0, 1.5, 2.0, 2.5, 3.0])
    assert math.isnan(m[0, 1])
    assert m[1:, 1] == pytest.approx([2.0, 2.0, 3.0, 4.0])


def test_never_worse_limits() -> None:
    signs = np.where(np.arange(T) % 2 == 0, 1.0, -1.0)[:, None]
    raw = score(_times(), np.zeros((T, 3)), signs * np.array([1.0, 1.0, 2.0]))
    same = score(_times(), np.zeros((T, 3)), signs * np.array([1.04, 1.0, 2.0]))
    assert never_worse(same, raw).ok
    worse_east = score(_times(), np.zeros((T, 3)), signs * np.array([1.06, 1.0, 2.0]))
    verdict = never_worse(worse_east, raw)
    assert not verdict.ok
    assert {c.name for c in verdict.failed} == {"rms_east"}
    # one epoch 0.6 m worse than raw's worst fails the worst-epoch margin (0.5 m) only
    spike = signs * np.array([1.0, 1.0, 2.0])
    spike[5, 0] = math.sqrt((math.sqrt(2.0) + 0.6) ** 2 - 1.0) * np.sign(spike[5, 0])
    verdict = never_worse(score(_times(), np.zeros((T, 3)), spike), raw)
    assert {c.name for c in verdict.failed} == {"h_worst"}


def test_enu_series_of_points_on_the_frame() -> None:
    frame = LocalFrame(35.0, 137.0, 40.0)
    lat, lon, alt = frame.to_geodetic(np.array([0.0, 100.0]), np.array([0.0, -50.0]), [0.0, 3.0])
    enu = enu_series(frame, lat, lon, alt)
    assert enu == pytest.approx(np.array([[0.0, 0.0, 0.0], [100.0, -50.0, 3.0]]), abs=1e-6)


def test_shapes_are_checked() -> None:
    with pytest.raises(ModelError):
        score(_times(3), np.zeros((3, 3)), np.zeros((4, 3)))
    with pytest.raises(ModelError):
        score(_times(2), np.zeros((3, 3)), np.zeros((3, 3)))
