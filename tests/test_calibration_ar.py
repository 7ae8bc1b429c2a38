"""AR order selection on exact second-order Gauss-Markov series (core/ar_models.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from gm_series import TABLE2, gm_series, one_step_prediction_var
from scipy import linalg

from markovgps.core import ar_models
from markovgps.core.ar_models import (
    KNEE_LOG_DROP,
    ar_poles,
    dominant_pair,
    fit_ar_orders,
    fpe_knee,
)
from markovgps.core.calibration import calibrate_axis
from markovgps.core.errors import ModelError


def exact_prediction_vars(
    beta: float, sigma_u: float, white: float, period_s: float, max_order: int
) -> np.ndarray:
    """Prediction error variance of the best AR(n) predictor, n = 0..max_order, from the
    exact autocovariance (normal equations on the true Toeplitz matrix)."""
    tau = np.arange(max_order + 1) * period_s
    r = sigma_u**2 * np.exp(-beta * tau) * (1.0 + beta * tau)
    r[0] += white**2
    out = [r[0]]
    for n in range(1, max_order + 1):
        a = linalg.solve_toeplitz(r[:n], r[1 : n + 1])
        out.append(r[0] - a @ r[1 : n + 1])
    return np.array(out)


def theory_knee(pred_vars: np.ndarray, n_rows: int) -> tuple[int, float]:
    """The knee (same definition as fpe_knee) of the exact curve, and its margin to the
    threshold (how far the deciding drops are from KNEE_LOG_DROP)."""
    orders = np.arange(pred_vars.size)
    fpe = pred_vars * (n_rows + orders) / (n_rows - orders)
    drops = -np.diff(np.log(fpe))
    sharp = np.flatnonzero(drops > KNEE_LOG_DROP)
    return int(sharp[-1]) + 1, float(np.min(np.abs(drops - KNEE_LOG_DROP)))


def yule_walker_residual_var(y: np.ndarray, order: int) -> float:
    """The textbook Yule-Walker estimate (biased sample autocovariance), for comparison."""
    x = y - y.mean()
    n = x.size
    r = np.array([x[: n - k] @ x[k:] / n for k in range(order + 1)])
    a = linalg.solve_toeplitz(r[:order], r[1 : order + 1])
    return float(r[0] - a @ r[1 : order + 1])


def test_least_squares_matches_true_prediction_error_and_yule_walker_does_not() -> None:
    rng = np.random.default_rng(11)
    beta, sigma_u = TABLE2[0]
    white = 0.001  # nearly noise-free: the one-step error is tiny against the variance
    y = gm_series(rng, 40_000, beta, sigma_u, white_sigma_m=white)
    truth = one_step_prediction_var(beta, sigma_u, 1.0, white)
    scan = fit_ar_orders(y - y.mean(), None, 10)
    ls = scan.fit(10).residual_var_m2
    yw = yule_walker_residual_var(y, 10)
    assert abs(ls / truth - 1.0) < 0.05
    assert yw / truth > 10.0  # Yule-Walker is wrong by more than an order of magnitude


@pytest.mark.parametrize(("axis", "white"), [(0, 0.02), (1, 0.0), (2, 0.02)])
def test_fpe_knee_is_two_when_white_noise_is_small(axis: int, white: float) -> None:
    rng = np.random.default_rng(100 + axis)
    beta, sigma_u = TABLE2[axis]
    y = gm_series(rng, 86_400, beta, sigma_u, white_sigma_m=white)
    scan = fit_ar_orders(y - y.mean(), None, 20)
    knee, margin = theory_knee(exact_prediction_vars(beta, sigma_u, white, 1.0, 20), scan.rows)
    assert knee == 2 and margin > 0.02
    assert fpe_knee(scan) == 2


@pytest.mark.parametrize(("axis", "white", "period_s"), [(0, 0.1, 1.0), (1, 0.3, 2.0)])
def test_fpe_knee_agrees_with_the_exact_curve(axis: int, white: float, period_s: float) -> None:
    rng = np.random.default_rng(200 + axis)
    beta, sigma_u = TABLE2[axis]
    y = gm_series(rng, 86_400, beta, sigma_u, dt_s=period_s, white_sigma_m=white)
    scan = fit_ar_orders(y - y.mean(), None, 20)
    knee, margin = theory_knee(exact_prediction_vars(beta, sigma_u, white, period_s, 20), scan.rows)
    assert margin > 0.02  # the case is not on the threshold
    assert knee > 2  # white noise moves the knee: the exact curve says so, not the fit
    assert fpe_knee(scan) == knee


def test_session_with_half_to_one_metre_white_noise_has_knee_two() -> None:
    rng = np.random.default_rng(300)
    for (beta, sigma_u), white in zip(TABLE2, (0.5, 0.75, 1.0), strict=True):
        y = gm_series(rng, 86_400, beta, sigma_u, white_sigma_m=white)
        y = y - y.mean()
        axis = calibrate_axis("a", y, np.ones(y.size, dtype=bool), 1.0)
        assert axis.ar_period_s > 1.0  # automatic period: the 1 Hz curve has no knee at 2
        assert axis.fpe_knee_order == 2
        # at the native rate the exact FPE curve keeps falling well past order 2
        drops = -np.diff(np.log(exact_prediction_vars(beta, sigma_u, white, 1.0, 20)))
        assert drops[2:].max() > KNEE_LOG_DROP / 2


def test_poles_of_a_known_polynomial_and_the_dominant_pair() -> None:
    poles = np.array([0.99 + 0.01j, 0.99 - 0.01j, -0.5 + 0.3j, -0.5 - 0.3j, 0.2])
    coeffs = -np.poly(poles)[1:].real
    found = ar_poles(coeffs)
    assert np.allclose(np.sort_complex(found), np.sort_complex(poles), atol=1e-9)
    assert np.all(np.diff(np.abs(found)) <= 1e-12)
    pair = dominant_pair(found)
    assert np.allclose(pair, [0.99 + 0.01j, 0.99 - 0.01j])
    real = dominant_pair(np.array([0.95 + 0j, 0.6 + 0.5j, 0.6 - 0.5j, 0.9 + 0j]))
    assert np.allclose(real, [0.95, 0.9])


def test_ar10_dominant_pair_sits_at_the_double_pole() -> None:
    rng = np.random.default_rng(400)
    beta, sigma_u = TABLE2[2]
    y = gm_series(rng, 86_400, beta, sigma_u, white_sigma_m=0.01)
    scan = fit_ar_orders(y - y.mean(), None, 20)
    pair = dominant_pair(ar_poles(scan.fit(10).coeffs))
    # The exact sampled model has a double pole at exp(-beta dt).
    assert np.all(np.abs(np.abs(pair) - math.exp(-beta)) < 0.005)


def test_gaps_use_only_complete_windows() -> None:
    rng = np.random.default_rng(500)
    beta, sigma_u = TABLE2[1]
    y = gm_series(rng, 30_000, beta, sigma_u, white_sigma_m=0.05)
    y = y - y.mean()
    valid = np.ones(y.size, dtype=bool)
    valid[rng.choice(y.size, 150, replace=False)] = False
    valid[10_000:12_000] = False
    corrupted = np.where(valid, y, 1e6)  # values in gaps must never be used
    gappy = fit_ar_orders(corrupted, valid, 5)
    full = fit_ar_orders(y, None, 5)
    assert gappy.rows < full.rows - 2000
    for a, b in zip(gappy.fits, full.fits, strict=True):
        assert abs(a.residual_var_m2 / b.residual_var_m2 - 1.0) < 0.05
        assert np.allclose(a.coeffs, b.coeffs, atol=0.05)


def test_too_short_series_is_a_model_error() -> None:
    with pytest.raises(ModelError):
        fit_ar_orders(np.arange(100.0), None, 20)


def test_blocked_factorisation_equals_one_block(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(600)
    beta, sigma_u = TABLE2[0]
    y = gm_series(rng, 20_000, beta, sigma_u, white_sigma_m=0.3)
    y = y - y.mean()
    whole = fit_ar_orders(y, None, 12)
    monkeypatch.setattr(ar_models, "QR_BLOCK_ROWS", 777)
    blocked = fit_ar_orders(y, None, 12)
    assert blocked.rows == whole.rows
    for a, b in zip(blocked.fits, whole.fits, strict=True):
        assert a.residual_var_m2 == pytest.approx(b.residual_var_m2, rel=1e-9)
        assert np.allclose(a.coeffs, b.coeffs, rtol=1e-7, atol=1e-9)
