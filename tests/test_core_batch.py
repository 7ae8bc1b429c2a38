"""The batch path: the closed-form Riccati solution, the two-level scan, and whole sessions
against the exact time-varying filter."""

from __future__ import annotations

import numpy as np
import pytest
from test_core_filters import QS, VD, _sessions

from markovgps.core.batch import affine_scan, filter_session
from markovgps.core.design import AxisDesign, BankDesign
from markovgps.core.kalman import gain_schedule, run_schedule
from markovgps.core.models import ErrorModel, VehicleModel
from markovgps.core.riccati import AxisRiccati, covariance_step, stacked_inverse


@pytest.mark.parametrize("scenario", [QS, VD], ids=lambda s: s.name)
@pytest.mark.parametrize("dt_s", [1.0, 0.2])
def test_closed_form_covariance_equals_exact_steps(scenario, dt_s: float) -> None:  # type: ignore[no-untyped-def]
    axis = scenario.truth.axes[2]
    phi, q = axis.transition(dt_s)
    H = axis.measurement_matrix(scenario.truth.velocity)
    r = scenario.white_var[4:6]
    _, P0 = axis.prior()
    P_pred0 = phi @ P0 @ phi.T + q
    ric = AxisRiccati.solve(phi, q, H, r, P_pred0)
    assert ric is not None
    steps = 3000
    closed = ric.filtered(np.arange(steps))
    _, _, P = covariance_step(np.eye(4), np.zeros((4, 4)), P_pred0, H, r)
    worst = 0.0
    for j in range(steps):
        if j:
            _, _, P = covariance_step(phi, q, P, H, r)
        worst = max(worst, float(np.abs(closed[j] - P).max() / np.abs(P).max()))
    assert worst < 1e-9
    # E = 0 is the steady state: a fixed point of the exact step
    _, _, nxt = covariance_step(phi, q, ric.P_inf, H, r)
    assert np.abs(nxt - ric.P_inf).max() < 1e-10 * np.abs(ric.P_inf).max()


def test_a_pole_on_the_unit_circle_has_no_closed_form() -> None:
    # a static antenna: the position is a random constant, P -> 0 like 1/k, no steady state
    axis = AxisDesign(VehicleModel(0.05, 0.0), ErrorModel(0.0122, 3.0))
    phi, q = axis.transition(1.0)
    H = axis.measurement_matrix(QS.truth.velocity)
    _, P0 = axis.prior()
    assert AxisRiccati.solve(phi, q, H, np.array([1.0, 0.01]), phi @ P0 @ phi.T + q) is None


@pytest.mark.parametrize("n", [2, 3, 4])
def test_stacked_inverses_equal_lapacks(n: int) -> None:
    rng = np.random.default_rng(n)
    m = rng.normal(size=(500, n, n)) + 3.0 * np.eye(n)
    assert np.allclose(stacked_inverse(m), np.linalg.inv(m), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("length", [1, 2, 17, 1000])
def test_the_two_level_scan_equals_stepping(length: int) -> None:
    rng = np.random.default_rng(length)
    A = rng.uniform(-0.5, 0.5, size=(length, 4, 4)) + 0.5 * np.eye(4)
    b = rng.normal(size=(length, 4))
    x0 = rng.normal(size=4)
    want = np.empty((length, 4))
    x = x0
    for j in range(length):
        x = A[j] @ x + b[j]
        want[j] = x
    assert np.allclose(affine_scan(A, b, x0), want, rtol=1e-10, atol=1e-10)


def test_a_day_equals_the_exact_filter() -> None:
    z = _sessions(VD, [19], epochs=30_000).z[0]
    sched = gain_schedule(VD.truth, np.ones(z.shape[0]), VD.white_var)
    _, x_filt = run_schedule(sched, z)
    est = filter_session(VD.truth, np.ones(z.shape[0]), z, VD.white_var)
    assert est.steady_epochs > 5000
    pos = VD.truth.position_index
    sigma = np.sqrt(sched.P_filt[:, pos, pos])
    assert float((np.abs(est.x[:, pos] - x_filt[:, pos]) / sigma).max()) < 0.005
    rel_var = np.abs(est.position_var_m2 - sched.P_filt[:, pos, pos]) / sigma**2
    assert float(rel_var.max()) <= 1.001e-3  # settle_rtol


def test_gaps_missing_rows_and_a_static_model() -> None:
    z = _sessions(QS, [21], epochs=5000).z[0].copy()
    dt = np.ones(5000)
    dt[2500] = 30.0
    z[3000:3010, 1::2] = np.nan
    est = filter_session(QS.truth, dt, z, QS.white_var)
    sched = gain_schedule(QS.truth, dt, QS.white_var, active=~np.isnan(z))
    _, x_filt = run_schedule(sched, z)
    assert np.allclose(est.x, x_filt, atol=0.05)
    # no closed form for a static antenna: every epoch is an exact step
    static = BankDesign(
        tuple(AxisDesign(VehicleModel(0.05, 0.0), a.error) for a in QS.truth.axes),
        QS.truth.velocity,
    )
    est = filter_session(static, dt[:600], z[:600], QS.white_var)
    sched = gain_schedule(static, dt[:600], QS.white_var)
    _, x_filt = run_schedule(sched, z[:600])
    assert est.steady_epochs == 0
    assert np.allclose(est.x, x_filt, rtol=1e-9, atol=1e-9)


def test_gain_schedule_runs_equal_exact_steps() -> None:
    # runs of identical epochs take the closed form in gain_schedule: against plain steps,
    # across a gap, a change of R and absent rows
    T = 3000
    dt = np.ones(T)
    dt[1500] = 7.0
    r = np.tile(QS.white_var, (T, 1))
    r[2000:] *= 1.5
    active = np.ones((T, 6), dtype=bool)
    active[2500:2600, 5] = False
    sched = gain_schedule(QS.truth, dt, r, active)
    _, P = QS.truth.prior()
    H = QS.truth.H
    worst = 0.0
    for k in range(T):
        phi, q = (np.eye(12), np.zeros((12, 12))) if k == 0 else QS.truth.transition(dt[k])
        Hk = np.asfortranarray(H * active[k][:, None])
        rk = np.where(active[k], r[k], 1.0)
        K, Pp, P = covariance_step(np.asfortranarray(phi), np.asfortranarray(q), P, Hk, rk)
        for got, want in ((sched.K[k], K), (sched.P_pred[k], Pp), (sched.P_filt[k], P)):
            worst = max(worst, float(np.abs(got - want).max() / np.abs(want).max()))
    assert worst < 1e-8


def test_one_epoch_sessions() -> None:
    z = np.zeros((1, 6))
    assert gain_schedule(QS.truth, np.ones(1), QS.white_var).epochs == 1
    assert filter_session(QS.truth, np.ones(1), z, QS.white_var).x.shape == (1, 12)
