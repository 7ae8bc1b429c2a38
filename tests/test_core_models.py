"""Exact discretisation: closed forms against Van Loan's matrix exponential (MODEL.md 4)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import expm_cond

from markovgps.core.errors import ModelError
from markovgps.core.models import (
    ErrorModel,
    VehicleModel,
    error_transition,
    van_loan,
    vehicle_transition,
)
from markovgps.core.studies.comparison import PAPER_TABLE2

RATES = [1e-4, 0.0122, 0.05, 0.5, 3.0]
DTS = [1e-3, 0.1, 1.0, 2.5, 10.0, 60.0]


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / max(float(np.max(np.abs(b))), 1e-300))


# Van Loan's exp(-A dt) loses its own accuracy once rate * dt is large; the
# semigroup test covers long intervals.
CASES = [(rate, dt) for rate in RATES for dt in DTS if rate * dt <= 20.0]


def _van_loan_condition(A: np.ndarray, noise_density: float, dt: float) -> float:
    """The relative condition number of the matrix exponential Van Loan's method takes
    (scipy's expm_cond, Frobenius norm), at least 1: its result is accurate to about
    eps times this, whatever BLAS computes it."""
    n = A.shape[0]
    m = np.zeros((2 * n, 2 * n))
    m[:n, :n] = -A
    m[n - 1, 2 * n - 1] = noise_density
    m[n:, n:] = A.T
    return max(1.0, float(expm_cond(m * dt)))


@pytest.mark.parametrize(("rate", "dt"), CASES)
def test_closed_forms_match_van_loan(rate: float, dt: float) -> None:
    # Phi: the oracle's own error, eps cond(expm), times a margin of 100 roundings for the
    # scaling-and-squaring steps. Q = Phi E12 cancels in its small entries: 1e-7 relative.
    eps = float(np.finfo(np.float64).eps)
    v = VehicleModel(rate, 0.7)
    phi, q = vehicle_transition(v, dt)
    phi_o, q_o = van_loan(v.A, v.noise_density, dt)
    assert _rel(phi, phi_o) < 100 * eps * _van_loan_condition(v.A, v.noise_density, dt)
    assert _rel(q, q_o) < 1e-7
    e = ErrorModel(rate, 3.0)
    phi, q = error_transition(e, dt)
    phi_o, q_o = van_loan(e.A, e.noise_density, dt)
    assert _rel(phi, phi_o) < 100 * eps * _van_loan_condition(e.A, e.noise_density, dt)
    assert _rel(q, q_o) < 1e-7


@settings(max_examples=300, derandomize=True, deadline=None)
@given(
    st.floats(1e-5, 5.0),
    st.floats(1e-3, 1e4),
    st.floats(1e-3, 1e4),
)
def test_semigroup_for_any_dt(rate: float, t1: float, t2: float) -> None:
    """Phi(t1 + t2) = Phi(t2) Phi(t1) and Q(t1 + t2) = Phi(t2) Q(t1) Phi(t2)^T + Q(t2)."""
    for model, fn in (
        (VehicleModel(rate, 1.3), vehicle_transition),
        (ErrorModel(rate, 2.0), error_transition),
    ):
        p1, q1 = fn(model, t1)  # type: ignore[arg-type]
        p2, q2 = fn(model, t2)  # type: ignore[arg-type]
        p12, q12 = fn(model, t1 + t2)  # type: ignore[arg-type]
        assert np.allclose(p12, p2 @ p1, rtol=1e-9, atol=1e-12)
        scale = max(float(np.max(np.abs(q12))), 1e-300)
        assert np.max(np.abs(q12 - (p2 @ q1 @ p2.T + q2))) <= 1e-8 * scale
        assert np.all(np.linalg.eigvalsh(q12) >= -1e-12 * scale)


def test_error_model_is_stationary_over_long_gaps() -> None:
    e = ErrorModel(0.0122, 37.419)
    p_inf = e.stationary_covariance
    for dt in (1.0, 100.0, 3600.0, 1e6):
        phi, q = error_transition(e, dt)
        assert np.allclose(phi @ p_inf @ phi.T + q, p_inf, rtol=1e-9, atol=1e-9)


def test_vehicle_velocity_is_stationary() -> None:
    v = VehicleModel(0.02, 2.0)
    for dt in (0.1, 1.0, 500.0):
        phi, q = vehicle_transition(v, dt)
        assert math.isclose(phi[1, 1] ** 2 * 4.0 + q[1, 1], 4.0, rel_tol=1e-12)


def test_table2_relations() -> None:
    """tau* = 2.146 / beta and sigma_w = 2 beta^(3/2) sigma_u hold for x and z (MODEL.md 2)."""
    x, y, z = PAPER_TABLE2
    assert abs(x.tau_star_s - 175.73) < 0.3 and abs(z.tau_star_s - 156.05) < 0.2
    assert abs(x.sigma_w - 0.1011) < 0.0005 and abs(z.sigma_w - 0.1694) < 0.0005
    # the paper's y row is inconsistent: its sigma_w would need sigma_u = 56.29 m
    assert abs(y.sigma_w - 0.1158) < 0.0005
    tau = x.tau_star_s
    assert math.isclose(
        float(x.autocorrelation(np.array(tau))), x.sigma_u_m**2 / math.e, rel_tol=1e-9
    )


@pytest.mark.parametrize(
    "make",
    [
        lambda: VehicleModel(0.0, 1.0),
        lambda: VehicleModel(0.1, -1.0),
        lambda: ErrorModel(-0.1, 1.0),
        lambda: ErrorModel(math.nan, 1.0),
        lambda: ErrorModel(0.1, math.inf),
    ],
)
def test_bad_parameters_raise_model_error(make: object) -> None:
    with pytest.raises(ModelError):
        make()  # type: ignore[operator]


def test_bad_dt_raises() -> None:
    with pytest.raises(ModelError):
        error_transition(ErrorModel(0.1, 1.0), 0.0)
    with pytest.raises(ModelError):
        vehicle_transition(VehicleModel(0.1, 1.0), math.inf)


@pytest.mark.parametrize("span_s", [0.5, 10.0, 1000.0, 21600.0, 1.0e6])
def test_variance_of_the_time_average_matches_its_integral(span_s: float) -> None:
    """(2 / T^2) int_0^T (T - tau) R(tau) dtau by the trapezoid rule on 2e5 intervals
    (error ~ T^2/n^2 relative, below 1e-8); for beta T = x >> 1 it is sigma^2 2 (2x - 3) / x^2
    (about 4 sigma^2 / (beta T)) up to terms in e^-x."""
    model = ErrorModel(1.0e-3, 1.5)
    tau = np.linspace(0.0, span_s, 200_001)
    oracle = 2.0 / span_s**2 * np.trapezoid((span_s - tau) * model.autocorrelation(tau), tau)
    assert model.mean_variance_m2(span_s) == pytest.approx(oracle, rel=1e-7)
    if span_s >= 1.0e6:
        x = 1.0e-3 * span_s
        assert model.mean_variance_m2(span_s) == pytest.approx(1.5**2 * 2 * (2 * x - 3) / x**2)


def test_van_loan_over_a_long_gap_equals_its_one_second_steps() -> None:
    """A Singer manoeuvre block (tau_a 2 s) over a 150 s gap: exp(-A dt) alone grows as
    e^75 and would leave nothing of Q. Doubled from a short step, (Phi, Q) equal the
    composition of 150 one-second steps, Q symmetric positive definite."""
    tau, sigma_a = 2.0, 4.0
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0 / tau]])
    density = 2.0 * sigma_a**2 / tau
    phi1, q1 = van_loan(A, density, 1.0)
    phi_n, q_n = np.eye(3), np.zeros((3, 3))
    for _ in range(150):
        phi_n, q_n = phi1 @ phi_n, phi1 @ q_n @ phi1.T + q1
    phi, q = van_loan(A, density, 150.0)
    assert _rel(phi, phi_n) < 1e-9
    assert _rel(q, q_n) < 1e-9
    assert np.all(np.linalg.eigvalsh(q) > 0.0)
