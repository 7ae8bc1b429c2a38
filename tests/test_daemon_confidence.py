"""The 95 % confidence radii behind eph and sep: closed forms, Monte Carlo, interpolants."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from markovgps.core.confidence import (
    circle_radius_exact_m,
    circle_radius_m,
    principal_variances_en,
    sphere_radius_exact_m,
    sphere_radius_m,
)
from markovgps.core.errors import ModelError


@pytest.mark.parametrize("radius", [circle_radius_exact_m, circle_radius_m])
def test_circle_radius_circular_closed_form_and_1d_limit(radius: object) -> None:
    assert callable(radius)
    for sigma in (0.01, 1.0, 300.0):
        assert radius(sigma**2, sigma**2) == pytest.approx(
            sigma * math.sqrt(-2 * math.log(0.05)), rel=1e-6
        )
    assert radius(4.0, 0.0) == pytest.approx(2 * stats.norm.ppf(0.975), rel=1e-6)
    assert radius(0.0, 0.0) == 0.0
    # other probabilities: circular case r = sigma * sqrt(-2 ln(1 - p))
    assert circle_radius_m(1.0, 1.0, 0.5) == pytest.approx(math.sqrt(-2 * math.log(0.5)), rel=1e-6)


@pytest.mark.parametrize("variances", [(9.0, 1.0), (1.0, 0.01), (2.0, 1.5)])
def test_circle_radius_against_monte_carlo(variances: tuple[float, float]) -> None:
    rng = np.random.default_rng(20261213)
    n = 400_000
    samples = rng.normal(size=(n, 2)) * np.sqrt(variances)
    radius = circle_radius_m(*variances)
    inside = np.mean(np.hypot(samples[:, 0], samples[:, 1]) <= radius)
    assert abs(inside - 0.95) < 4 * math.sqrt(0.95 * 0.05 / n)


def test_circle_radius_is_not_trace_based() -> None:
    # 1.96 * sqrt(trace) would give 1.96 * sqrt(2) = 2.77 for unit sigmas; the truth is 2.45.
    assert circle_radius_m(1.0, 1.0) < 1.96 * math.sqrt(2.0) - 0.3


@pytest.mark.parametrize(
    ("radius", "rel"), [(sphere_radius_exact_m, 1e-6), (sphere_radius_m, 2e-5)]
)
def test_sphere_radius_closed_forms(radius: object, rel: float) -> None:
    assert callable(radius)
    chi2_3 = math.sqrt(stats.chi2.ppf(0.95, 3))
    assert radius([4.0, 4.0, 4.0]) == pytest.approx(2 * chi2_3, rel=rel)
    assert radius([1.0, 1.0, 0.0]) == pytest.approx(math.sqrt(-2 * math.log(0.05)), rel=rel)
    assert radius([0.0, 1.0, 0.0]) == pytest.approx(stats.norm.ppf(0.975), rel=rel)
    assert radius([0.0, 0.0, 0.0]) == 0.0
    assert sphere_radius_m([1.0, 1.0, 1.0], 0.5) == pytest.approx(
        math.sqrt(stats.chi2.ppf(0.5, 3)), rel=1e-6
    )


def test_sphere_radius_monte_carlo() -> None:
    rng = np.random.default_rng(7)
    n = 400_000
    variances = np.array([9.0, 1.0, 4.0])
    radius = sphere_radius_m(list(variances))
    samples = rng.normal(size=(n, 3)) * np.sqrt(variances)
    inside = np.mean(np.linalg.norm(samples, axis=1) <= radius)
    assert abs(inside - 0.95) < 4 * math.sqrt(0.95 * 0.05 / n)


def test_radius_rejects_bad_input() -> None:
    with pytest.raises(ModelError):
        circle_radius_m(-1.0, 1.0)
    with pytest.raises(ModelError):
        circle_radius_m(1.0, 1.0, probability=1.0)
    with pytest.raises(ModelError):
        sphere_radius_m([1.0, 1.0])
    with pytest.raises(ModelError):
        sphere_radius_exact_m([1.0, math.nan, 1.0])


def test_principal_variances_match_numpy() -> None:
    cov = np.array([[3.0, 1.2], [1.2, 2.0]])
    major, minor = principal_variances_en(3.0, 2.0, 1.2)
    assert (minor, major) == pytest.approx(tuple(np.linalg.eigvalsh(cov)))


def test_interpolants_agree_with_the_quadrature() -> None:
    rng = np.random.default_rng(11)
    for ratio in [0.0, 1e-9, 1e-3, 1.0, *rng.random(30)]:
        assert circle_radius_m(2.0, 2.0 * ratio) == pytest.approx(
            circle_radius_exact_m(2.0, 2.0 * ratio), rel=1e-7
        )
    for u, v in [(0.0, 0.0), (1.0, 1.0), (1.0, 0.0), (1e-6, 0.5), *rng.random((30, 2))]:
        variances = (3.0, 3.0 * u, 3.0 * u * v)
        assert sphere_radius_m(variances) == pytest.approx(
            sphere_radius_exact_m(variances), rel=2e-5
        )
