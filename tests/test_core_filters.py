"""The Kalman bank against truth on simulated data, its own covariance, gaps, gate, resets."""

from __future__ import annotations

import math

import numpy as np
import pytest

from markovgps.core.covariance_analysis import position_error_variance
from markovgps.core.design import AxisDesign, BankDesign, VelocityModel
from markovgps.core.kalman import KalmanBank, gain_schedule, run_schedule
from markovgps.core.models import ErrorModel, VehicleModel
from markovgps.core.simulation import truth_prior_covariance
from markovgps.core.smoother import smooth, smoother_gains
from markovgps.core.studies.comparison import SCENARIOS

QS = SCENARIOS["quasi-static"]
VD = SCENARIOS["vehicle-doppler"]


def _sessions(scenario, seeds, epochs=None):  # type: ignore[no-untyped-def]
    return scenario.sessions(seeds, epochs)


@pytest.mark.parametrize("scenario", [QS, VD], ids=lambda s: s.name)
def test_augmented_filter_is_consistent_and_beats_raw(scenario) -> None:  # type: ignore[no-untyped-def]
    """NEES ~ 1 within its sampling error over 40 seeds, and error well below raw."""
    truth = scenario.truth
    sims = _sessions(scenario, list(range(100, 140)))
    sched = gain_schedule(truth, np.ones(scenario.epochs), scenario.white_var)
    _, x_filt = run_schedule(sched, sims.z)
    pos = truth.position_index
    err = x_filt[..., pos] - sims.true_position_m(truth)
    w = scenario.window_mask
    var = sched.P_filt[:, pos, pos][w]
    per_seed = (err[:, w, :] ** 2 / var).mean(axis=1)  # (seeds, axes)
    nees = per_seed.mean(axis=0)
    se = per_seed.std(axis=0, ddof=1) / math.sqrt(per_seed.shape[0])
    assert np.all(np.abs(nees - 1.0) < 4.0 * se), (nees, se)
    raw = sims.z[..., 0::2][:, w, :] - sims.true_position_m(truth)[:, w, :]
    assert np.all(
        np.sqrt((err[:, w] ** 2).mean(axis=(0, 1))) < 0.45 * np.sqrt((raw**2).mean(axis=(0, 1)))
    )


def test_nis_is_chi_square_with_six_dof() -> None:
    sims = _sessions(QS, [5], epochs=4000)
    bank = KalmanBank(QS.truth)
    nis = [bank.step(1.0, sims.z[0, k], QS.white_var).nis for k in range(4000)]
    mean = float(np.mean(nis[100:]))
    assert abs(mean - 6.0) < 0.3  # sd of the mean of 3900 chi2(6) draws: 0.055


def test_online_bank_equals_gain_schedule_and_steady_path_is_exact() -> None:
    sims = _sessions(QS, [7], epochs=45_000)
    z = sims.z[0]
    sched = gain_schedule(QS.truth, np.ones(z.shape[0]), QS.white_var)
    _, x_filt = run_schedule(sched, z)
    bank = KalmanBank(QS.truth)
    never_steady = KalmanBank(QS.truth, steady_rtol=0.0)
    worst = worst_steady = 0.0
    became_steady = None
    for k in range(z.shape[0]):
        bank.step(1.0, z[k], QS.white_var)
        never_steady.step(1.0, z[k], QS.white_var)
        if bank.steady and became_steady is None:
            became_steady = k
        worst = max(worst, float(np.max(np.abs(never_steady.x - x_filt[k]))))
        worst_steady = max(worst_steady, float(np.max(np.abs(bank.x - never_steady.x))))
    assert became_steady is not None and not never_steady.steady
    assert worst < 1e-6
    assert worst_steady < 1e-4  # P frozen at its converged value: differences far below 1 mm
    assert np.allclose(bank.P, never_steady.P, rtol=1e-6)


def test_steady_path_with_a_row_that_is_never_measured() -> None:
    # NMEA has no vertical speed: one row is absent in every epoch; the steady path must
    # still engage, equal the exact filter, and leave when that row does get a measurement
    z = _sessions(QS, [8], epochs=40_000).z[0].copy()
    z[:, 5] = np.nan
    z[39_000, 5] = 0.0  # a receiver that reports a vertical speed once
    bank = KalmanBank(QS.truth)
    never_steady = KalmanBank(QS.truth, steady_rtol=0.0)
    worst = 0.0
    for k in range(z.shape[0]):
        rep = bank.step(1.0, z[k], QS.white_var)
        never_steady.step(1.0, z[k], QS.white_var)
        assert rep.dof == (6 if k == 39_000 else 5)
        if k == 38_999:
            assert bank.steady and np.isfinite(rep.nis)
        worst = max(worst, float(np.max(np.abs(bank.x - never_steady.x))))
    assert not never_steady.steady and bank.rejected == never_steady.rejected == 0
    assert worst < 1e-4


def test_matched_filter_covariance_analysis_reproduces_its_own_p() -> None:
    truth = QS.truth
    dt = np.ones(QS.epochs)
    sched = gain_schedule(truth, dt, QS.white_var)
    var = position_error_variance(
        truth, truth_prior_covariance(truth, 100.0), QS.white_var, dt, sched
    )
    own = sched.P_filt[:, truth.position_index, truth.position_index]
    w = QS.window_mask
    assert np.allclose(var[w], own[w], rtol=1e-3)
    # the filter's diffuse prior is wider than the truth's 100 m: early on it is conservative
    assert np.all(var[5] <= own[5])


def test_mismatched_standard_filter_error_matches_covariance_analysis() -> None:
    """The standard filter's own P is wildly optimistic; the covariance analysis is not."""
    truth = QS.truth
    dt = np.ones(QS.epochs)
    sched = gain_schedule(QS.standard_design, dt, QS.designer_standard_var())
    predicted = position_error_variance(
        truth, truth_prior_covariance(truth, 100.0), QS.white_var, dt, sched
    )
    sims = _sessions(QS, list(range(200, 240)))
    _, x_filt = run_schedule(sched, sims.z)
    err = x_filt[..., QS.standard_design.position_index] - sims.true_position_m(truth)
    w = QS.window_mask
    per_seed = (err[:, w, :] ** 2).mean(axis=1)
    se = per_seed.std(axis=0, ddof=1) / math.sqrt(per_seed.shape[0])
    assert np.all(np.abs(per_seed.mean(axis=0) - predicted[w].mean(axis=0)) < 4.0 * se)
    own = sched.P_filt[:, 0, 0][w].mean()
    assert float(predicted[w].mean()) > 20.0 * float(own)


def test_smoother_beats_filter_and_is_consistent() -> None:
    truth = QS.truth
    sched = gain_schedule(truth, np.ones(QS.epochs), QS.white_var)
    gains = smoother_gains(sched)
    sims = _sessions(QS, list(range(300, 330)))
    x_pred, x_filt = run_schedule(sched, sims.z)
    xs = smooth(gains, x_pred, x_filt)
    pos = truth.position_index
    true = sims.true_position_m(truth)
    w = QS.window_mask
    rms_f = np.sqrt(((x_filt[..., pos] - true)[:, w] ** 2).mean(axis=(0, 1)))
    rms_s = np.sqrt(((xs[..., pos] - true)[:, w] ** 2).mean(axis=(0, 1)))
    assert np.all(rms_s < rms_f)
    assert np.all(
        np.diagonal(gains.P_smooth, axis1=1, axis2=2)
        <= np.diagonal(sched.P_filt, axis1=1, axis2=2) + 1e-9
    )
    per_seed = (((xs[..., pos] - true)[:, w] ** 2) / gains.P_smooth[:, pos, pos][w]).mean(axis=1)
    se = per_seed.std(axis=0, ddof=1) / math.sqrt(per_seed.shape[0])
    assert np.all(np.abs(per_seed.mean(axis=0) - 1.0) < 4.0 * se)


def test_gap_rediscretises_and_outage_reinitialises() -> None:
    sims = _sessions(QS, [9], epochs=1200)
    z = sims.z[0]
    bank = KalmanBank(QS.truth, outage_limit_s=300.0)
    for k in range(600):
        bank.step(1.0, z[k], QS.white_var)
    var_before = bank.position_var_m2.copy()
    rep = bank.step(120.0, z[720], QS.white_var)  # a 2-minute gap: exact prediction, no restart
    assert not rep.reinitialised and bank.reinitialisations == 0
    # the same gap through a gain schedule gives the same covariance
    dts = np.ones(601)
    dts[600] = 120.0
    zz = np.concatenate([z[:600], z[720:721]])
    sched = gain_schedule(QS.truth, dts, QS.white_var)
    assert np.allclose(bank.P, sched.P_filt[-1], rtol=1e-9, atol=1e-9)
    assert np.all(sched.P_pred[-1][QS.truth.position_index, QS.truth.position_index] > var_before)
    _, xf = run_schedule(sched, zz)
    assert np.allclose(bank.x, xf[-1], atol=1e-6)
    rep = bank.step(400.0, z[1120], QS.white_var)  # longer than the outage limit: restart
    assert rep.reinitialised and bank.reinitialisations == 1


def test_gate_rejects_and_counts_an_outlier() -> None:
    sims = _sessions(QS, [11], epochs=900)
    z = sims.z[0]
    gated = KalmanBank(QS.truth, gate_probability=0.9999)
    skipped = KalmanBank(QS.truth)
    for k in range(899):
        zk = z[k].copy()
        if k == 800:
            zk[0] += 500.0  # a 500 m jump on the east position
            rep = gated.step(1.0, zk, QS.white_var)
            assert not rep.accepted and rep.nis > 100.0
            nothing = skipped.step(1.0, np.full(6, np.nan), QS.white_var)
            assert nothing.accepted and nothing.dof == 0  # no data is not a gate rejection
        else:
            assert gated.step(1.0, zk, QS.white_var).accepted
            skipped.step(1.0, zk, QS.white_var)
    assert gated.rejected == 1 and skipped.rejected == 0
    assert np.allclose(gated.x, skipped.x, atol=1e-9)  # rejected = predicted only, like no data


def test_missing_velocity_and_2d_fix_rows() -> None:
    """Absent rows carry no information; they equal a measurement with infinite variance."""
    sims = _sessions(VD, [13], epochs=600)
    z = sims.z[0].copy()
    z[::3, 1::2] = np.nan  # every third epoch without velocity
    z[::7, 4:6] = np.nan  # every seventh without height (a 2-D fix): no vertical update
    bank = KalmanBank(VD.truth)
    vague = KalmanBank(VD.truth)
    for k in range(z.shape[0]):
        bank.step(1.0, z[k], VD.white_var)
        r = VD.white_var.copy()
        zk = z[k].copy()
        r[np.isnan(zk)] = 1e30
        zk[np.isnan(zk)] = 0.0
        vague.step(1.0, zk, r)
    assert np.allclose(bank.x, vague.x, atol=1e-6)
    assert np.all(np.linalg.eigvalsh(bank.P) > 0.0)


def test_reset_error_state_keeps_position_and_restarts_u() -> None:
    sims = _sessions(QS, [15], epochs=900)
    bank = KalmanBank(QS.truth)
    for k in range(900):
        bank.step(1.0, sims.z[0, k], QS.white_var)
    pos, var = bank.position_m.copy(), bank.position_var_m2.copy()
    bank.reset_error_state()
    assert np.array_equal(bank.position_m, pos) and np.array_equal(bank.position_var_m2, var)
    assert np.all(bank.error_m == 0.0)
    assert np.all(np.linalg.eigvalsh(bank.P) > 0.0)
    assert bank.step(1.0, sims.z[0, 899], QS.white_var).accepted


@pytest.mark.slow
def test_joseph_form_stays_symmetric_positive_definite_for_a_million_steps() -> None:
    """10^6 general-path steps (R jitters, dt varies: the steady shortcut never engages)."""
    design = BankDesign(
        tuple(AxisDesign(VehicleModel(0.05, 0.03), ErrorModel(0.0122, 2.0)) for _ in range(3)),
        VelocityModel.DOPPLER,
    )
    rng = np.random.default_rng(17)
    bank = KalmanBank(design)
    base = np.tile([1.0, 0.01], 3)
    steps = 1_000_000
    jitter = rng.uniform(0.5, 2.0, size=(1000, 6))
    zs = rng.normal(size=(1000, 6))
    for k in range(steps):
        bank.step(1.0 + 0.5 * (k % 3), zs[k % 1000], base * jitter[k % 1000])
    assert not bank.steady
    P = bank.P
    assert np.max(np.abs(P - P.T)) <= 1e-12 * np.max(np.abs(P))
    assert np.linalg.eigvalsh(P).min() > 0.0
    np.linalg.cholesky(P)
