"""The continuous-time models of MODEL.md and their exact discretisation.

Per axis:

* vehicle (MODEL.md section 3): state [x, x'], ``x'' = -alpha x' + w_x`` with
  driving-noise density ``2 alpha sigma_x^2``;
* correlated receiver error (MODEL.md section 2): state [u, u'],
  ``u'' + 2 beta u' + beta^2 u = w_u`` with density ``4 beta^3 sigma_u^2``;
* augmented (MODEL.md section 5): [x, x', u, u'] = blockdiag(vehicle, error).

Discretisation over any ``dt_s > 0`` is exact (MODEL.md section 4): Phi =
expm(A dt) and Q = int_0^dt expm(A s) G q G^T expm(A^T s) ds, by closed forms
(a few dozen flops). Van Loan's matrix exponential (:func:`van_loan`) is the
test oracle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .errors import ModelError

FloatArray = NDArray[np.float64]

# Below this value of (rate * dt) the closed forms switch to their Taylor
# series, where the direct formula would cancel digits.
_SERIES_BELOW = 0.05
_SERIES_TERMS = 18


@dataclass(frozen=True, slots=True)
class VehicleModel:
    """Velocity as first-order Gauss-Markov: correlation rate alpha (1/s), sigma_x (m/s).

    ``sigma_x_mps = 0`` is an antenna that does not move (static).
    """

    alpha_per_s: float
    sigma_x_mps: float

    def __post_init__(self) -> None:
        if not (self.alpha_per_s > 0.0 and math.isfinite(self.alpha_per_s)):
            raise ModelError(f"alpha_per_s must be > 0, got {self.alpha_per_s!r}")
        if not (self.sigma_x_mps >= 0.0 and math.isfinite(self.sigma_x_mps)):
            raise ModelError(f"sigma_x_mps must be >= 0, got {self.sigma_x_mps!r}")

    @property
    def noise_density(self) -> float:
        """q = 2 alpha sigma_x^2 (m^2 s^-3)."""
        return 2.0 * self.alpha_per_s * self.sigma_x_mps**2

    @property
    def A(self) -> FloatArray:
        """Continuous system matrix (2x2)."""
        return np.array([[0.0, 1.0], [0.0, -self.alpha_per_s]])


@dataclass(frozen=True, slots=True)
class ErrorModel:
    """Second-order Gauss-Markov position error: rate beta (1/s), standard deviation sigma_u (m)."""

    beta_per_s: float
    sigma_u_m: float

    def __post_init__(self) -> None:
        if not (self.beta_per_s > 0.0 and math.isfinite(self.beta_per_s)):
            raise ModelError(f"beta_per_s must be > 0, got {self.beta_per_s!r}")
        if not (self.sigma_u_m >= 0.0 and math.isfinite(self.sigma_u_m)):
            raise ModelError(f"sigma_u_m must be >= 0, got {self.sigma_u_m!r}")

    @property
    def noise_density(self) -> float:
        """q = 4 beta^3 sigma_u^2 (m^2 s^-3)."""
        return 4.0 * self.beta_per_s**3 * self.sigma_u_m**2

    @property
    def sigma_w(self) -> float:
        """sqrt of the driving-noise density, 2 beta^(3/2) sigma_u (m s^-3/2); Table 2's sigma_w."""
        return float(2.0 * self.beta_per_s**1.5 * self.sigma_u_m)

    @property
    def tau_star_s(self) -> float:
        """The 1/e correlation time, 2.146 / beta (s) (root of exp(-t)(1+t) = 1/e)."""
        return _ONE_OVER_E_ROOT / self.beta_per_s

    @property
    def stationary_covariance(self) -> FloatArray:
        """Stationary covariance of [u, u'] (2x2): diag(sigma_u^2, beta^2 sigma_u^2)."""
        s2 = self.sigma_u_m**2
        return np.array([[s2, 0.0], [0.0, self.beta_per_s**2 * s2]])

    @property
    def A(self) -> FloatArray:
        """Continuous system matrix (2x2)."""
        b = self.beta_per_s
        return np.array([[0.0, 1.0], [-b * b, -2.0 * b]])

    def mean_variance_m2(self, span_s: float) -> float:
        """Variance of the error's time average over ``span_s`` (m^2):
        (2 / T^2) int_0^T (T - tau) R(tau) dtau = sigma_u^2 2 I / x^2 with x = beta T and
        I = x A0 + (x - 1) A1 - A2, A_n = int_0^x s^n e^-s ds; sigma_u^2 at T = 0, about
        4 sigma_u^2 / (beta T) for beta T >> 1 (it shrinks only as T / tau grows)."""
        x = self.beta_per_s * span_s
        if x < 1e-3:
            return self.sigma_u_m**2 * (1.0 - x * x / 12.0)  # rho = 1 - s^2/2 + O(s^3)
        e = math.exp(-x)
        a0, a1, a2 = 1.0 - e, 1.0 - e * (1.0 + x), 2.0 - e * (x * x + 2.0 * x + 2.0)
        return self.sigma_u_m**2 * 2.0 * (x * a0 + (x - 1.0) * a1 - a2) / (x * x)

    def autocorrelation(self, tau_s: FloatArray) -> FloatArray:
        """R(tau) = sigma_u^2 exp(-beta |tau|) (1 + beta |tau|) (m^2), MODEL.md section 2."""
        bt = self.beta_per_s * np.abs(tau_s)
        return np.asarray(self.sigma_u_m**2 * np.exp(-bt) * (1.0 + bt), dtype=np.float64)


def _solve_one_over_e() -> float:
    """Root t of exp(-t) (1 + t) = exp(-1), by Newton's method (t = 2.1462...)."""
    t = 2.0
    for _ in range(50):
        f = math.exp(-t) * (1.0 + t) - math.exp(-1.0)
        df = -t * math.exp(-t)
        t -= f / df
    return t


_ONE_OVER_E_ROOT = _solve_one_over_e()


def _exp_moment(n: int, c: float, dt_s: float) -> float:
    """int_0^dt s^n exp(-c s) ds, exactly (series for small c dt, closed form otherwise)."""
    x = c * dt_s
    if x < _SERIES_BELOW * 10:
        # sum_k (-c)^k / k! * dt^(n+k+1) / (n+k+1)
        total = 0.0
        term = dt_s ** (n + 1)  # (-c)^k dt^(n+k+1) / k!
        for k in range(_SERIES_TERMS + 12):
            total += term / (n + k + 1)
            term *= -x / (k + 1)
        return total
    # n!/c^(n+1) * (1 - exp(-x) sum_{k<=n} x^k/k!)
    partial = 0.0
    term = 1.0
    for k in range(n + 1):
        partial += term
        term *= x / (k + 1)
    return float(math.factorial(n) / c ** (n + 1) * (1.0 - math.exp(-x) * partial))


def vehicle_transition(model: VehicleModel, dt_s: float) -> tuple[FloatArray, FloatArray]:
    """(Phi, Q) of the vehicle model over ``dt_s`` (2x2 each), MODEL.md sections 3-4.

    Phi = [[1, (1 - e)/alpha], [0, e]], e = exp(-alpha dt);
    Q = q [[(alpha dt - 2(1 - e) + (1 - e^2)/2) / alpha^3, (1 - e)^2 / (2 alpha^2)],
           [., (1 - e^2) / (2 alpha)]].
    """
    _check_dt(dt_s)
    a = model.alpha_per_s
    q = model.noise_density
    x = a * dt_s
    one_minus_e = -math.expm1(-x)
    phi = np.array([[1.0, one_minus_e / a], [0.0, 1.0 - one_minus_e]])
    if x < _SERIES_BELOW:
        # x - 2(1 - e^-x) + (1 - e^-2x)/2 = sum_{k>=3} (-x)^k (2 - 2^(k-1)) / k!
        bracket = 0.0
        term = -x  # (-x)^k / k! at k = 1
        for k in range(2, _SERIES_TERMS + 3):
            term *= -x / k
            if k >= 3:
                bracket += term * (2.0 - 2.0 ** (k - 1))
    else:
        bracket = x - 2.0 * one_minus_e + 0.5 * -math.expm1(-2.0 * x)
    q11 = q * bracket / a**3
    q12 = q * 0.5 * (one_minus_e / a) ** 2
    q22 = q * 0.5 * -math.expm1(-2.0 * x) / a
    return phi, np.array([[q11, q12], [q12, q22]])


def error_transition(model: ErrorModel, dt_s: float) -> tuple[FloatArray, FloatArray]:
    """(Phi, Q) of the second-order Gauss-Markov error over ``dt_s`` (2x2 each), MODEL.md 2, 4.

    Phi = exp(-beta dt) [[1 + beta dt, dt], [-beta^2 dt, 1 - beta dt]] (double pole -beta);
    Q = q [[I2, I1 - beta I2], [., I0 - 2 beta I1 + beta^2 I2]] with
    I_n = int_0^dt s^n exp(-2 beta s) ds, the impulse responses being
    s exp(-beta s) for u and (1 - beta s) exp(-beta s) for u'.
    """
    _check_dt(dt_s)
    b = model.beta_per_s
    q = model.noise_density
    e = math.exp(-b * dt_s)
    phi = e * np.array([[1.0 + b * dt_s, dt_s], [-b * b * dt_s, 1.0 - b * dt_s]])
    i0 = _exp_moment(0, 2.0 * b, dt_s)
    i1 = _exp_moment(1, 2.0 * b, dt_s)
    i2 = _exp_moment(2, 2.0 * b, dt_s)
    q11 = q * i2
    q12 = q * (i1 - b * i2)
    q22 = q * (i0 - 2.0 * b * i1 + b * b * i2)
    return phi, np.array([[q11, q12], [q12, q22]])


def van_loan(A: FloatArray, noise_density: float, dt_s: float) -> tuple[FloatArray, FloatArray]:
    """(Phi, Q) by Van Loan's method for noise input G = e_n (the last state), MODEL.md 4.

    E = expm([[-A, G q G^T], [0, A^T]] h) = [[., E12], [0, E22]];
    Phi(h) = E22^T, Q(h) = Phi E12. The block exp(-A h) grows as e^(rate h) for a decay
    rate of A, and Q = Phi E12 cancels that growth: over a long interval (a Singer
    manoeuvre of 2 s over a 150 s gap: e^75) nothing of Q would be left. So h = dt / 2^m
    with rate * h <= 1 (``rate`` = the largest |A_ii|, a decay rate of the forms used
    here), and the interval is doubled m times, exactly:
    Phi(2h) = Phi(h)^2, Q(2h) = Phi(h) Q(h) Phi(h)^T + Q(h). The test oracle for the
    closed forms, and the Singer block's discretisation.
    """
    from scipy.linalg import expm  # the oracle only; keep scipy out of the daemon's path

    n = A.shape[0]
    gqg = np.zeros((n, n))
    gqg[-1, -1] = noise_density
    m = np.zeros((2 * n, 2 * n))
    m[:n, :n] = -A
    m[:n, n:] = gqg
    m[n:, n:] = A.T
    rate_dt = float(np.abs(np.diag(A)).max()) * dt_s
    doublings = math.ceil(math.log2(rate_dt)) if rate_dt > 1.0 else 0
    e = expm(m * (dt_s / 2.0**doublings))
    phi = e[n:, n:].T
    q = phi @ e[:n, n:]
    for _ in range(doublings):
        q = phi @ q @ phi.T + q
        phi = phi @ phi
    return np.asarray(phi, dtype=np.float64), np.asarray(0.5 * (q + q.T), dtype=np.float64)


def _check_dt(dt_s: float) -> None:
    if not (dt_s > 0.0 and math.isfinite(dt_s)):
        raise ModelError(f"dt_s must be a finite number > 0, got {dt_s!r}")
