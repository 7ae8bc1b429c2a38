"""The self-calibrating filter (core/adaptive.py) and its study (core/studies/adaptive_study.py)."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from markovgps.core.adaptive import (
    BLOCK_SLOTS,
    AdaptiveConfig,
    AdaptiveFilter,
    AxisEstimate,
    LagSums,
    fit_variogram,
    refit_axes,
    whittle_log_se,
    widen_for_swap,
)
from markovgps.core.design import AxisDesign, BankDesign, VelocityModel
from markovgps.core.errors import ModelError
from markovgps.core.kalman import gain_schedule
from markovgps.core.models import ErrorModel
from markovgps.core.riccati import riccati_position_var
from markovgps.core.studies.adaptive_study import (
    run_adaptive,
    run_adaptive_batch,
    run_study,
    study_json,
)
from markovgps.core.studies.comparison import SCENARIOS, Scenario

QS = SCENARIOS["quasi-static"]
VD = SCENARIOS["vehicle-doppler"]


def _sessions(scenario: Scenario, epochs: int, seeds: list[int]) -> np.ndarray:
    return np.asarray(scenario.sessions(seeds, epochs).z)


def _prior(scenario: object, beta: float, sigma: float) -> BankDesign:
    truth = scenario.truth  # type: ignore[attr-defined]
    return BankDesign(
        tuple(AxisDesign(ax.vehicle, ErrorModel(beta, sigma)) for ax in truth.axes),
        truth.velocity,
    )


def test_lag_sums_equal_a_direct_count_with_gaps() -> None:
    rng = np.random.default_rng(5)
    n = 3 * BLOCK_SLOTS + 17  # several blocks
    t = np.cumsum(rng.choice([1.0, 1.0, 1.0, 2.0, 7.0], size=n))  # gaps of 1 and 6 slots
    y = np.cumsum(rng.standard_normal((n, 2)), axis=0)
    y[rng.random(n) < 0.05, 1] = np.nan  # an axis absent now and then
    sums = LagSums(2, 1.0, 40.0, 12)
    for k in range(n):
        sums.add(float(t[k]), y[k])
    lags_s, gamma, pairs = sums.variogram()
    slot = np.rint(t - t[0]).astype(int)
    grid = np.full((slot[-1] + 1, 2), np.nan)
    grid[slot] = y
    for i, lag in enumerate(sums.lags):
        d = grid[lag:] - grid[:-lag]
        ok = np.isfinite(d)
        assert np.array_equal(pairs[i], ok.sum(axis=0))
        expect = 0.5 * np.where(ok, d, 0.0).__pow__(2).sum(axis=0) / ok.sum(axis=0)
        assert np.allclose(gamma[i], expect, rtol=1e-12)
    assert lags_s[0] == 1.0 and lags_s[-1] == 40.0


def test_one_outlier_does_not_move_the_variogram() -> None:
    z = _sessions(QS, 3000, [3])[0, :, 0::2]
    clean, spiked = LagSums(3, 1.0, 300.0, 24), LagSums(3, 1.0, 300.0, 24)
    for k in range(z.shape[0]):
        clean.add(float(k), z[k])
        spiked.add(float(k), z[k] + (np.array([800.0, 0.0, 0.0]) if k == 2000 else 0.0))
    g_clean, g_spiked = clean.variogram()[1], spiked.variogram()[1]
    assert spiked.screened >= 1
    assert np.allclose(g_spiked, g_clean, rtol=0.01)


def test_riccati_doubling_equals_the_recursion() -> None:
    axis = QS.truth.axes[0]
    for velocity in VelocityModel:
        design = BankDesign((axis,), velocity)
        sched = gain_schedule(design, np.ones(3000), QS.white_var[:2])
        for n in (1, 2, 3, 17, 1000, 3000):
            v = riccati_position_var(axis, velocity, 1.0, QS.white_var[:2], n)
            assert v == pytest.approx(sched.P_filt[n - 1, 0, 0], rel=1e-7)


def test_fit_is_exact_on_a_model_variogram_and_clips_to_its_range() -> None:
    lags = np.geomspace(1.0, 3000.0, 64).round()
    beta, sigma, white = 0.0137, 41.0, 2.5
    bt = beta * lags
    gamma = white**2 + sigma**2 * (1.0 - np.exp(-bt) * (1.0 + bt))
    pairs = np.full(lags.size, 1e4)
    fit = fit_variogram(lags, gamma, pairs, 0.003, 20000.0, (1e-3, 0.5))
    assert fit is not None
    assert fit[0] == pytest.approx(beta, rel=2e-3)
    assert fit[1] == pytest.approx(sigma, rel=2e-3)
    assert fit[2] == pytest.approx(white, rel=1e-2)
    # the hysteresis: a model within 10 % stays, one further off is swapped
    cfg = AdaptiveConfig()
    prior = AxisEstimate(math.nan, math.nan, math.nan, math.inf, math.inf)
    near = [ErrorModel(beta * 1.05, sigma * 0.96)]
    far = [ErrorModel(beta * 1.3, sigma)]
    g2 = gamma[:, None]
    p2 = pairs[:, None]
    _, kept, changed, fitted = refit_axes(lags, g2, p2, 20000.0, near, [prior], cfg)
    assert fitted and changed == () and kept == tuple(near)
    _, new, changed, _ = refit_axes(lags, g2, p2, 20000.0, far, [prior], cfg)
    assert changed == (0,) and new[0].beta_per_s == pytest.approx(beta, rel=2e-3)
    # a huge error is clipped to the configured range
    big = white**2 + 5000.0**2 * (1.0 - np.exp(-bt) * (1.0 + bt))
    est, new, _, _ = refit_axes(lags, big[:, None], p2, 20000.0, near, [prior], cfg)
    assert new[0].sigma_u_m == cfg.sigma_u_range_m[1] == est[0].sigma_u_m


def test_estimates_on_a_long_session_agree_with_the_truth_within_their_bound() -> None:
    z = _sessions(QS, 21600, [11])[0]
    af = AdaptiveFilter(_prior(QS, 0.05, 10.0), gate_probability=0.9999)
    for k in range(z.shape[0]):
        af.lag_sums.add(float(k), z[k, 0::2])
    af.refit()
    for est, true in zip(af.learned.estimates, QS.errors, strict=True):
        assert 0.0 < est.beta_log_se < 0.1 and 0.0 < est.sigma_u_log_se < 0.1
        assert abs(math.log(est.beta_per_s / true.beta_per_s)) < 4.0 * est.beta_log_se
        assert abs(math.log(est.sigma_u_m / true.sigma_u_m)) < 4.0 * est.sigma_u_log_se
    # the bound falls as 1 / sqrt(span)
    a = whittle_log_se(0.0122, 37.4, 3.0, 1.0, 3600.0)
    b = whittle_log_se(0.0122, 37.4, 3.0, 1.0, 4 * 3600.0)
    assert b[0] == pytest.approx(a[0] / 2.0) and b[1] == pytest.approx(a[1] / 2.0)


@pytest.mark.parametrize(
    ("scenario", "freeze_mps"),
    [(QS, 0.15), (SCENARIOS["vehicle-paper"], 3.5)],  # the second pauses now and then
)
def test_batched_study_runner_equals_the_adaptive_filter(
    scenario: object, freeze_mps: float
) -> None:
    z = _sessions(scenario, 2400, [1, 2])
    # swaps at 20, 30, 40 min keep the state
    cfg = AdaptiveConfig(replay_s=600.0, freeze_speed_mps=freeze_mps)
    prior = _prior(scenario, 0.005, 10.0)
    batch = run_adaptive_batch(prior, z, scenario.white_var, 1.0, cfg)  # type: ignore[attr-defined]
    for s in range(2):
        est, var, af = run_adaptive(prior, z[s], scenario.white_var, 1.0, cfg)  # type: ignore[attr-defined]
        if scenario is not QS:
            assert 200 < af.frozen_epochs < 2200
        assert af.swaps >= 2 and af.swaps == batch.learned[s].swaps
        for mine, theirs in zip(af.learned.in_use, batch.learned[s].in_use, strict=True):
            assert mine.beta_per_s == pytest.approx(theirs.beta_per_s, rel=1e-9)
            assert mine.sigma_u_m == pytest.approx(theirs.sigma_u_m, rel=1e-9)
        assert af.bank.rejected == batch.rejected[s]
        assert np.allclose(est, batch.position_m[s], atol=1e-6)
        assert np.allclose(var, batch.position_var_m2[s], rtol=1e-7)


def test_a_swap_keeps_the_state_and_widens_only_along_x_minus_u() -> None:
    z = _sessions(QS, 900, [4])[0]
    af = AdaptiveFilter(QS.truth, AdaptiveConfig(first_fit_s=1e9, replay_s=0.0))
    for k in range(z.shape[0]):
        af.step(1.0, z[k], QS.white_var)
    x0, P0 = af.bank.x.copy(), af.bank.P.copy()
    bigger = tuple(ErrorModel(e.beta_per_s, 2.0 * e.sigma_u_m) for e in QS.errors)
    af.swap_errors(bigger)
    x1, P1 = af.bank.x, af.bank.P
    assert np.array_equal(x0, x1)
    summed = np.zeros(12)
    summed[[0, 2]] = 1.0  # x + u of axis 0
    assert summed @ P1 @ summed == pytest.approx(summed @ P0 @ summed, rel=1e-9)
    assert P1[0, 0] > 1.5 * P0[0, 0]
    np.linalg.cholesky(P1)
    # a model that trusts itself more changes nothing in P
    widened = widen_for_swap(
        P0[:4, :4],
        QS.truth.axes[0],
        AxisDesign(QS.vehicle, ErrorModel(QS.errors[0].beta_per_s, 10.0)),
        QS.velocity,
        1.0,
        QS.white_var[:2],
        900,
    )
    assert np.array_equal(widened, P0[:4, :4])


def test_the_gate_does_not_starve_the_estimator_and_gaps_are_fine() -> None:
    z = _sessions(QS, 1500, [6])[0]
    af = AdaptiveFilter(_prior(QS, 0.005, 10.0), gate_probability=0.9999)
    dt_prev = 1.0
    fixes = 0
    for k in range(z.shape[0]):
        if k % 97 == 50:
            dt_prev += 1.0  # drop this epoch: the next one comes after a gap
            continue
        zk = z[k].copy()
        if k % 50 == 0:
            zk[5] = np.nan  # no vertical velocity in this epoch
        af.step(dt_prev, zk, QS.white_var)
        fixes += 1
        dt_prev = 1.0
    assert af.bank.rejected > 100  # the bad prior's gate rejects many fixes ...
    af.lag_sums.flush()
    assert af.lag_sums.present[:2].tolist() == [fixes] * 2  # ... the estimator saw every one
    assert af.fits >= 2 and af.swaps >= 1
    assert all(np.isfinite(af.bank.x))


def test_motion_compensation_keeps_a_moving_antennas_fit_honest() -> None:
    z = _sessions(VD, 7200, [8])[0]
    comp = AdaptiveFilter(_prior(VD, 0.05, 10.0))
    raw = AdaptiveFilter(_prior(VD, 0.05, 10.0), AdaptiveConfig(compensate_motion=False))
    assert comp.compensating and not raw.compensating
    for k in range(z.shape[0]):
        comp.lag_sums.add(float(k), z[k, 0::2], z[k, 1::2], VD.white_var[1::2])
        raw.lag_sums.add(float(k), z[k, 0::2])
    comp.refit()
    raw.refit()
    for c, r, true in zip(comp.learned.estimates, raw.learned.estimates, VD.errors, strict=True):
        assert abs(math.log(c.sigma_u_m / true.sigma_u_m)) < 4.0 * c.sigma_u_log_se
        assert abs(math.log(c.beta_per_s / true.beta_per_s)) < 4.0 * c.beta_log_se
        assert r.sigma_u_m > 3.0 * true.sigma_u_m  # the vehicle's motion read as error


def test_state_round_trips_through_json() -> None:
    z = _sessions(QS, 1800, [9])[0]
    a = AdaptiveFilter(_prior(QS, 0.05, 100.0), gate_probability=0.9999)
    for k in range(1500):
        a.step(1.0, z[k], QS.white_var)
    state = json.loads(json.dumps(a.to_state()))
    b = AdaptiveFilter.from_state(_prior(QS, 0.05, 100.0), state, gate_probability=0.9999)
    assert b.errors == a.errors and b.learned.estimates == a.learned.estimates
    assert b.learned.fits == a.learned.fits and b.learned.swaps == a.learned.swaps
    assert b.lag_sums.span_s == pytest.approx(a.lag_sums.span_s)
    la, lb = a.lag_sums.variogram(), b.lag_sums.variogram()
    assert np.array_equal(la[2], lb[2]) and np.allclose(la[1], lb[1], equal_nan=True)
    with pytest.raises(ModelError):
        AdaptiveFilter.from_state(_prior(QS, 0.05, 100.0), {"version": 1})
    two_axes = BankDesign(QS.truth.axes[:2], QS.velocity)
    with pytest.raises(ModelError):
        AdaptiveFilter.from_state(two_axes, state)
    # the restored filter runs on and keeps learning from the saved sums
    pairs_before = b.lag_sums.pairs.copy()
    for k in range(1500, 1800):
        b.step(1.0, z[k], QS.white_var)
    short = b.lag_sums.lags < 300  # the recent history is not saved: long lags wait
    assert (b.lag_sums.variogram()[2][short] > pairs_before[short]).all()


def test_study_is_paired_with_the_known_filter() -> None:
    """A guess equal to the truth that never swaps, without a gate, is the known filter."""
    same = dataclasses.replace(QS, errors=(ErrorModel(0.0122, 37.4),) * 3)
    never = AdaptiveConfig(hysteresis=1e9)
    study = run_study(
        same, [3, 4], guesses=((0.0122, 37.4),), hours=1.0, config=never, gate_probability=None
    )
    (g,) = study.guesses
    assert g.swaps_median == 0
    assert g.ratio["h1"] == pytest.approx(1.0, abs=1e-9)
    assert g.nees["h1"] == pytest.approx(study.known_nees["h1"], rel=1e-9)


def test_study_json_schema() -> None:
    study = run_study(QS, [1, 2], guesses=((0.05, 100.0),), hours=0.6)
    doc = json.loads(json.dumps(study_json("adaptive-quasi-static", study)))
    assert doc["scenario"] == "adaptive-quasi-static" and doc["seeds"] == 2
    assert set(doc["known"]) >= {"rms_h3_6_m", "rms_h5_6_m"}
    (g,) = doc["guesses"]
    for key in ("beta0_per_s", "sigma_u0_m", "ratio_h1", "ratio_h3_6", "ratio_h5_6", "nees_h3_6"):
        assert key in g
    assert len(g["beta_final_per_s"]) == 3 and len(g["sigma_u_final_m"]) == 3
    assert 0.5 < g["ratio_h1"] < 3.0  # the window exists; the later ones do not at 0.6 h
    assert g["ratio_h3_6"] is None or math.isnan(g["ratio_h3_6"])


def test_simulate_cli_accepts_the_adaptive_scenarios() -> None:
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "markovgps.daemon.commands.cli",
            "simulate",
            "--scenario",
            "adaptive-quasi-static",
            "--plot",
            "x.png",
        ],
        capture_output=True,
        check=False,
        text=True,
        timeout=60,
    )
    assert out.returncode == 2 and "not available for adaptive" in out.stderr


def test_dead_reckoning_breaks_across_a_long_gap_or_a_missing_velocity() -> None:
    sums = LagSums(1, 1.0, 30.0, 30)
    one = np.ones(1)
    for t in range(40):
        sums.add(float(t), one * t, one, one * 0.01)  # moving at 1 m/s: compensated flat
    for t in range(48, 60):  # 8 s without fixes: too long to dead-reckon across
        sums.add(float(t), one * t, one, one * 0.01)
    sums.add(60.0, one * 60, np.full(1, np.nan), one * 0.01)  # no velocity
    for t in range(61, 70):
        sums.add(float(t), one * t, one, one * 0.01)
    lags_s, gamma, pairs = sums.variogram()
    # pairs only within each segment (40, 12 and 9 fixes long)
    for lag, n in zip(sums.lags, pairs[:, 0], strict=True):
        assert n == max(40 - lag, 0) + max(12 - lag, 0) + max(9 - lag, 0)
    assert np.allclose(gamma[pairs[:, 0] > 0, 0], -0.5 * 0.01 * lags_s[pairs[:, 0] > 0])


def test_a_quiet_start_does_not_screen_the_later_noise_out() -> None:
    """600 s of centimetre noise (an antenna standing still, longer than a block of the
    sums), then 3000 s of 1 m white noise (driving in multipath): the jump screen's limit
    follows the spread, so the lag-1 variogram measures the later noise (1 m^2 over 3000
    of 3600 pairs, 0.83 m^2, within +-15 %: 3000 chi-square(1)-like terms give +-8 % at 3
    sigma), where a limit frozen on the quiet start screened the metre-level fixes out.
    A gross outlier is still screened."""
    rng = np.random.default_rng(12)
    sums = LagSums(1, 1.0, 8.0, 4)
    noise = np.concatenate([rng.normal(0.0, 0.01, 600), rng.normal(0.0, 1.0, 3000)])
    noise[2500] += 1.0e5  # a fix 100 km off
    for k, v in enumerate(noise):
        sums.add(float(k), np.array([v]))
    _, gamma, _ = sums.variogram()
    expected = (600 * 0.01**2 + 3000 * 1.0) / 3600
    assert gamma[0, 0] == pytest.approx(expected, rel=0.15)
    assert sums.screened >= 1
