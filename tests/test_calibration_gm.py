"""Second-order Gauss-Markov fit on exact simulated sessions (core/gauss_markov_fit.py)."""

from __future__ import annotations

import numpy as np
import pytest
from gm_series import TABLE2, gm_series

from markovgps.core.errors import ModelError
from markovgps.core.gauss_markov_fit import X_1E, GaussMarkovFit, fit_gauss_markov

DAY = 86_400
WHITE = (0.5, 0.75, 1.0)


def fit_day(rng: np.random.Generator, axis: int, white: float, n: int = DAY) -> GaussMarkovFit:
    beta, sigma_u = TABLE2[axis]
    y = gm_series(rng, n, beta, sigma_u, white_sigma_m=white)
    return fit_gauss_markov(y - y.mean(), None, 1.0)


def test_x_1e_is_the_root_of_the_correlation() -> None:
    assert abs(np.exp(-X_1E) * (1.0 + X_1E) - np.exp(-1.0)) < 1e-12
    assert abs(X_1E - 2.146) < 5e-4


@pytest.mark.slow
def test_recovers_beta_and_sigma_u_on_day_long_sessions() -> None:
    rng = np.random.default_rng(20)
    beta_ok = sigma_ok = total = 0
    for _ in range(8):
        for axis, white in enumerate(WHITE):
            fit = fit_day(rng, axis, white)
            beta, sigma_u = TABLE2[axis]
            beta_ok += abs(fit.beta_per_s / beta - 1.0) <= 0.15
            sigma_ok += abs(fit.sigma_u_m / sigma_u - 1.0) <= 0.08
            total += 1
            assert abs(fit.white_sigma_m / white - 1.0) < 0.05
            assert fit.warnings == ()
    # "most axes": the estimators' spread (about 6 % and 3.5 % at beta T = 1000) puts
    # about 98 % inside; demand 85 %.
    assert beta_ok >= 0.85 * total
    assert sigma_ok >= 0.85 * total


@pytest.mark.slow
def test_confidence_intervals_cover_at_their_stated_rate() -> None:
    rng = np.random.default_rng(21)
    covered_beta = covered_sigma = total = 0
    for _ in range(40):
        for axis, white in enumerate(WHITE):
            fit = fit_day(rng, axis, white, n=DAY // 2)  # 12 h: beta T = 530 to 600
            beta, sigma_u = TABLE2[axis]
            lo, hi = fit.beta_ci_per_s
            covered_beta += lo <= beta <= hi
            lo, hi = fit.sigma_u_ci_m
            covered_sigma += lo <= sigma_u <= hi
            total += 1
    # 120 intervals each at 95 %: binomial sd 2 %; accept 88 % .. 99.5 %
    for covered in (covered_beta, covered_sigma):
        assert 0.88 * total <= covered <= 0.995 * total


def test_reproduces_table2_relations() -> None:
    rng = np.random.default_rng(22)
    paper_sigma_w = (0.1011, 0.1825, 0.1694)
    for axis in range(3):
        beta, sigma_u = TABLE2[axis]
        fit = fit_day(rng, axis, 0.5)
        assert fit.tau_star_s is not None
        # measured 1/e crossing against 2.146 / beta (two different estimators)
        assert abs(fit.tau_star_s * fit.beta_per_s / X_1E - 1.0) < 0.15
        assert abs(fit.sigma_w / (2.0 * fit.beta_per_s**1.5 * fit.sigma_u_m) - 1.0) < 1e-12
        truth_sigma_w = 2.0 * beta**1.5 * sigma_u
        assert abs(fit.sigma_w / truth_sigma_w - 1.0) < 0.3
        if axis == 1:
            # the printed y row (0.1825) is inconsistent with its own beta and sigma_u
            assert abs(fit.sigma_w - truth_sigma_w) < abs(fit.sigma_w - paper_sigma_w[1])
        else:
            assert abs(fit.sigma_w / paper_sigma_w[axis] - 1.0) < 0.3


def test_one_over_e_cross_check_survives_large_white_noise() -> None:
    rng = np.random.default_rng(23)
    beta, sigma_u = TABLE2[0]
    y = gm_series(rng, DAY, beta, sigma_u, white_sigma_m=3.0)
    fit = fit_gauss_markov(y - y.mean(), None, 1.0)
    assert fit.beta_1e_per_s is not None
    assert abs(fit.beta_1e_per_s / beta - 1.0) < 0.15
    assert abs(fit.beta_per_s / beta - 1.0) < 0.15
    assert abs(fit.white_sigma_m / 3.0 - 1.0) < 0.05


def test_gaps_are_handled() -> None:
    rng = np.random.default_rng(24)
    beta, sigma_u = TABLE2[2]
    y = gm_series(rng, DAY, beta, sigma_u, white_sigma_m=0.5)
    valid = rng.random(DAY) > 0.1  # 10 % of epochs missing at random
    for start in rng.choice(DAY - 600, 6, replace=False):
        valid[start : start + 600] = False  # and six ten-minute outages
    y = y - y[valid].mean()
    fit = fit_gauss_markov(np.where(valid, y, np.nan), valid, 1.0)
    assert abs(fit.beta_per_s / beta - 1.0) < 0.15
    assert abs(fit.sigma_u_m / sigma_u - 1.0) < 0.1
    assert abs(fit.white_sigma_m / 0.5 - 1.0) < 0.05
    lo, hi = fit.beta_ci_per_s
    assert lo < fit.beta_per_s < hi


def test_short_session_warns() -> None:
    rng = np.random.default_rng(25)
    fit = fit_day(rng, 0, 0.5, n=3600)  # beta T = 44
    assert any("too short" in w for w in fit.warnings)
    assert fit.sigma_u_ci_m[1] / fit.sigma_u_ci_m[0] > 1.3  # and the interval says so


def test_no_correlation_structure_is_a_model_error() -> None:
    rng = np.random.default_rng(26)
    with pytest.raises(ModelError):
        fit_gauss_markov(rng.standard_normal(20), None, 1.0)
