"""Test helper: exact samples of a second-order Gauss-Markov process (no dependency on core/).

The process is u'' + 2 beta u' + beta^2 u = w_u with E[w_u(t) w_u(s)] = 4 beta^3 sigma_u^2
delta(t - s) (MODEL.md section 2). It is discretised exactly: Phi = expm(A dt) and Q from Van
Loan's block exponential; samples are drawn through the discrete state recursion, run as two
linear filters (one per component of the driving noise) by ``scipy.signal.lfilter``, after a
burn-in long enough (40 / beta) that the start-up transient is below double precision.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import linalg, signal

from markovgps.core.frames import LocalFrame

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class ExactModel:
    """The exact discrete model of one axis at sample period ``dt_s``."""

    beta_per_s: float
    sigma_u_m: float
    dt_s: float
    phi: FloatArray  # (2, 2) state transition of [u, u']
    q: FloatArray  # (2, 2) process noise covariance, m^2 and (m/s)^2


def exact_model(beta_per_s: float, sigma_u_m: float, dt_s: float = 1.0) -> ExactModel:
    """Phi and Q of the second-order Gauss-Markov model by Van Loan's method."""
    a = np.array([[0.0, 1.0], [-(beta_per_s**2), -2.0 * beta_per_s]])
    g = np.array([[0.0], [1.0]])
    q_density = 4.0 * beta_per_s**3 * sigma_u_m**2
    block = np.zeros((4, 4))
    block[:2, :2] = -a
    block[:2, 2:] = g @ g.T * q_density
    block[2:, 2:] = a.T
    e = linalg.expm(block * dt_s)
    phi = e[2:, 2:].T
    q = phi @ e[:2, 2:]
    return ExactModel(beta_per_s, sigma_u_m, dt_s, phi, 0.5 * (q + q.T))


def gm_series(
    rng: np.random.Generator,
    n: int,
    beta_per_s: float,
    sigma_u_m: float,
    *,
    dt_s: float = 1.0,
    white_sigma_m: float = 0.0,
) -> FloatArray:
    """``n`` stationary samples of u (metres) at period ``dt_s``, plus white noise if asked."""
    model = exact_model(beta_per_s, sigma_u_m, dt_s)
    burn = int(np.ceil(40.0 / (beta_per_s * dt_s)))
    chol = np.linalg.cholesky(model.q)
    eps = rng.standard_normal((2, n + burn))
    h = np.array([[1.0, 0.0]])
    u = np.zeros(n + burn)
    for i in range(2):
        num, den = signal.ss2tf(model.phi, chol[:, i : i + 1], h, np.zeros((1, 1)))
        u += signal.lfilter(num[0], den, eps[i])
    out: FloatArray = u[burn:]
    if white_sigma_m > 0.0:
        out = out + white_sigma_m * rng.standard_normal(n)
    return out


def one_step_prediction_var(
    beta_per_s: float, sigma_u_m: float, dt_s: float, white_sigma_m: float
) -> float:
    """Variance (m^2) of the best one-step prediction error of u + white noise, infinite past.

    It is the innovation variance of the steady-state Kalman filter of the exact discrete
    model (discrete algebraic Riccati equation), H P H^T + R.
    """
    model = exact_model(beta_per_s, sigma_u_m, dt_s)
    h = np.array([[1.0, 0.0]])
    r = np.array([[white_sigma_m**2]])
    p = linalg.solve_discrete_are(model.phi.T, h.T, model.q, r)
    return float((h @ p @ h.T + r)[0, 0])


#: The paper's Table 2 (beta 1/s, sigma_u m) for its x, y, z axes.
TABLE2 = ((0.01220, 37.419), (0.01380, 35.711), (0.01375, 52.528))
#: A geodetic marker for simulated sessions (lat_deg, lon_deg, alt_m).
MARKER = (30.52780, 114.35660, 45.0)


def static_session(
    rng: np.random.Generator,
    n: int,
    params: tuple[tuple[float, float], ...] = TABLE2,
    *,
    dt_s: float = 1.0,
    white_sigma_m: tuple[float, float, float] = (0.5, 0.75, 1.0),
    t0_s: float = 1.7e9,
) -> tuple[FloatArray, FloatArray]:
    """A static session: times (n,) s and east/north/up errors (n, 3) m about MARKER."""
    enu = np.column_stack(
        [
            gm_series(rng, n, beta, sigma, dt_s=dt_s, white_sigma_m=white)
            for (beta, sigma), white in zip(params, white_sigma_m, strict=True)
        ]
    )
    return t0_s + dt_s * np.arange(n), enu


def write_session_csv(path: str, times_s: FloatArray, enu_m: FloatArray) -> None:
    """Write fixes (time_s, lat_deg, lon_deg, alt_m) of ENU offsets from MARKER as CSV."""
    lat, lon, alt = LocalFrame(*MARKER).to_geodetic(enu_m[:, 0], enu_m[:, 1], enu_m[:, 2])
    table = np.column_stack([times_s, lat, lon, alt])
    np.savetxt(
        path,
        table,
        delimiter=",",
        fmt=("%.3f", "%.10f", "%.10f", "%.4f"),
        header="time_s,lat_deg,lon_deg,alt_m",
        comments="",
    )


def gm1_series(rng: np.random.Generator, n: int, tau_s: float, sigma_m: float) -> FloatArray:
    """``n`` stationary samples (m, at 1 s) of a first-order Gauss-Markov process: the exact
    AR(1) x_k = a x_(k-1) + sqrt(1 - a^2) sigma e_k, a = exp(-1 / tau), started stationary."""
    a = float(np.exp(-1.0 / tau_s))
    e = rng.standard_normal(n) * sigma_m * np.sqrt(1.0 - a * a)
    e[0] = sigma_m * rng.standard_normal()
    out: FloatArray = signal.lfilter([1.0], [1.0, -a], e)
    return out
