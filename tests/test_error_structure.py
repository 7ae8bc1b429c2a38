"""The multi-scale error fit (core/error_structure.py) on simulated series of known parameters."""

from __future__ import annotations

import math

import numpy as np
import pytest
from gm_series import gm1_series, gm_series

from markovgps.core import error_structure as es
from markovgps.core.errors import ModelError

N_12H = 43200
SLOW = {"beta_per_s": 1e-3, "sigma_u_m": 1.5}
FAST = {"fast_tau_s": 60.0, "fast_sigma_m": 0.5}
WHITE = {"white_sigma_m": 0.2}
#: Recovery within this many of the fit's own standard errors (in the log).
Z_MAX = 3.5


def _all_present(n: int) -> np.ndarray:
    return np.ones(n, dtype=bool)


def _multi_scale(seed: int, fast_order: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    y = gm_series(rng, N_12H, SLOW["beta_per_s"], SLOW["sigma_u_m"], white_sigma_m=0.2)
    if fast_order == 1:
        return y + gm1_series(rng, N_12H, FAST["fast_tau_s"], FAST["fast_sigma_m"])
    beta_fast = es.X_1E / FAST["fast_tau_s"]  # the same 1/e time
    return y + gm_series(rng, N_12H, beta_fast, FAST["fast_sigma_m"])


def test_structure_function_of_white_noise_and_its_variance() -> None:
    """White noise: D = 2 sigma^2 at every lag, and var(ln D^) = (3 n - k) / n^2 for n
    differences at lag k: each square has relative variance 2, and the n - k pairs of
    differences k apart share a sample, so their squares covary by 1/2 of that."""
    n, sigma = 20000, 0.3
    y = np.random.default_rng(3).standard_normal(n) * sigma
    sf = es.structure_function(y, _all_present(n), 1.0)
    var_log = (3.0 * sf.pairs - sf.lags) / sf.pairs**2
    rel_se = np.sqrt(var_log)
    assert np.all(np.abs(sf.d_m2 / (2 * sigma**2) - 1.0) < 5.0 * rel_se)
    cov = es._lag_covariance(sf, es.ErrorComponents(sigma, 1.0, 0.0))
    np.testing.assert_allclose(np.diag(cov), var_log, rtol=1e-9)


@pytest.mark.parametrize(("fast_order", "model"), [(1, es.MULTI), (2, es.MULTI2)])
def test_multi_scale_parameters_are_recovered(fast_order: int, model: str) -> None:
    fit = es.fit_error_structure(_multi_scale(11, fast_order), _all_present(N_12H), 1.0)
    assert fit.chosen.model == model
    assert fit.chosen.components.fast_order == fast_order
    truth = SLOW | FAST | WHITE
    for estimate in fit.chosen.estimates:
        assert estimate.ci is not None, estimate.name
        z = (math.log(estimate.value) - math.log(truth[estimate.name])) / estimate.se_log
        assert abs(z) < Z_MAX, (estimate.name, estimate.value, estimate.se_log)
        low, high = estimate.ci
        assert low < estimate.value < high
    # the single GM2 is far worse by the criterion, and by its plain misfit
    assert fit.single.aic > fit.chosen.aic + 100
    assert fit.single.rms_log > 2 * fit.chosen.rms_log


@pytest.mark.parametrize("seed", [1, 3])
def test_a_single_gm2_stays_single(seed: int) -> None:
    rng = np.random.default_rng(seed)
    y = gm_series(rng, N_12H, SLOW["beta_per_s"], SLOW["sigma_u_m"], white_sigma_m=0.2)
    fit = es.fit_error_structure(y, _all_present(N_12H), 1.0)
    assert fit.chosen.model == es.SINGLE
    truth = SLOW | WHITE
    for estimate in fit.chosen.estimates:
        z = (math.log(estimate.value) - math.log(truth[estimate.name])) / estimate.se_log
        assert abs(z) < Z_MAX, estimate.name
    # a Gaussian single GM2 leaves the residual its lag covariance predicts: chi2 ~ dof
    assert fit.single.chi2 < fit.single.dof + 5 * math.sqrt(2 * fit.single.dof)


def test_gaps_do_not_bias_the_structure_function() -> None:
    n = N_12H
    y = _multi_scale(5, 1)
    valid = np.random.default_rng(6).random(n) > 0.2  # a fifth of the slots missing
    valid[10000:11800] = False  # and a 30 min outage
    full = es.structure_function(y, _all_present(n), 1.0)
    holes = es.structure_function(np.where(valid, y, np.nan), valid, 1.0)
    assert np.array_equal(full.lags, holes.lags)
    cov = es._lag_covariance(holes, es.ErrorComponents(0.2, 1e-3, 1.5, 60.0, 0.5))
    # the same realisation: the two estimates differ by far less than either's own error
    assert np.all(np.abs(np.log(holes.d_m2 / full.d_m2)) < 3.0 * np.sqrt(np.diag(cov)))


def test_steps_are_counted_and_floor_the_white_noise() -> None:
    """A quantised output (q = 0.185 m) with 12 one-epoch steps of 1.2 m."""
    n, q = N_12H, 0.185
    rng = np.random.default_rng(21)
    smooth = gm_series(rng, n, 2e-3, 0.8)
    at = np.sort(rng.choice(np.arange(1000, n - 1000), size=12, replace=False))
    steps = np.zeros(n)
    signs = rng.choice([-1.0, 1.0], size=at.size)
    steps[at] = 1.2 * signs
    y = q * np.round((smooth + np.cumsum(steps)) / q)
    comp = es.fit_error_structure(y, _all_present(n), 1.0).chosen.components
    stats = es.measure_steps(y, _all_present(n), 1.0, comp)
    # the 0.999 quantile of |increment| is one quantum: floor = q / (sqrt(2) z_0.9995)
    assert stats.step_1s_m == pytest.approx(q, rel=1e-9)
    assert stats.white_floor_m == pytest.approx(q / (math.sqrt(2.0) * 3.2905267), rel=1e-7)
    assert stats.count == 12
    assert stats.step_sigma_m is not None and abs(stats.step_sigma_m - 1.2) < 2 * q
    assert stats.step_interval_s == pytest.approx(n / 12)


def test_the_floor_keeps_a_gaussian_white_noise() -> None:
    """White noise of sigma: the normal step is sqrt(2) z_0.9995 sigma, so the floor is sigma
    (to the sampling error of a 0.999 quantile of 20,000 increments, a few per cent)."""
    n, sigma = 20000, 0.3
    y = np.random.default_rng(8).standard_normal(n) * sigma
    stats = es.measure_steps(y, _all_present(n), 1.0, es.ErrorComponents(sigma, 1.0, 0.0))
    assert stats.white_floor_m == pytest.approx(sigma, rel=0.1)
    assert stats.count == 0


def test_an_undetermined_parameter_has_no_interval() -> None:
    """Half an hour of a process with a 6 h correlation time: sigma_u is not determined."""
    n = 1800
    y = gm_series(np.random.default_rng(2), n, 1e-4, 1.0, white_sigma_m=0.05)
    fit = es.fit_error_structure(y, _all_present(n), 1.0)
    sigma_u = fit.single.estimate("sigma_u_m")
    assert sigma_u.ci is None and sigma_u.se_log == math.inf
    assert not fit.single.determined


def test_too_short_a_series_is_a_model_error() -> None:
    with pytest.raises(ModelError, match="usable lags"):
        es.fit_error_structure(np.arange(20.0), _all_present(20), 1.0)
