"""Fit of the second-order Gauss-Markov error model to one axis of a static session.

Model (MODEL.md section 2): the observed error is y = u + v, u second-order Gauss-Markov with
autocovariance R(tau) = sigma_u^2 exp(-beta |tau|) (1 + beta |tau|), v white with variance
sigma_v^2, which shows up at lag 0 only. Estimators, on a regular grid with missing samples:

* Sample autocovariance (gap-aware): with x = y * m (m = 1 where a sample exists),
  R^(k) = sum_t x_t x_(t+k) / sum_t m_t m_(t+k), both sums by one FFT each. The series is the
  error about the session mean, which lowers every R^(k) by var(mean); the fit includes that
  bias exactly (var(mean) = sigma_u^2 c(beta) from the pair counts).
* beta, sigma_u: least squares of R^(k) against sigma_u^2 (rho(k dt) - c(beta)) over lags
  1..L (lag 0 carries the white noise and is left out), L = the lag where the sample
  autocorrelation falls to FIT_RHO_END. sigma_u^2 enters linearly, so the fit is a bounded
  one-dimensional search in ln beta with sigma_u^2 solved in closed form.
* White noise: the variogram at small lags, gamma(k) = sigma_v^2 + sigma_u^2 (1 - rho(k dt)),
  is fitted with sigma_v^2 + a k^2 + b k^3 + c k^4 (the expansion of 1 - rho is
  beta^2 tau^2 / 2 - beta^3 tau^3 / 3 + beta^4 tau^4 / 8 - ...), and its intercept is
  sigma_v^2. Differences of near neighbours cancel u's large, slow part, so this is far
  sharper than R^(0) - sigma_u^2.
* tau*: measured where the sample autocorrelation R^(k) / (R^(0) - sigma_v^2) first falls
  below 1/e (linear interpolation between lags), independent of the fitted beta; the model
  says tau* = X_1E / beta with X_1E = 2.1462. beta_1e = X_1E / tau* is the cross-check
  estimator: white noise cannot move it (it is removed from lag 0 and absent elsewhere).
* Confidence intervals: asymptotic, by the sandwich formula of the least-squares fit with
  Bartlett's covariance of the sample autocovariances,
  Cov(R^(k), R^(l)) = (C(k - l) + C(k + l)) / sqrt(n_k n_l), C(d) = sum_m R(m) R(m + d),
  evaluated at the fitted model (white noise included at lag 0); n_k is the number of sample
  pairs at lag k (exact for a gap-free series, an approximation with gaps). The intervals are
  symmetric in ln beta and ln sigma_u.
* Session length: the relative standard error of sigma_u is about 0.5 sqrt(5 / (beta T))
  (the sample variance of this process has variance 5 sigma_u^4 / (beta T)); below
  beta T = MIN_BETA_T (10 % on sigma_u) the fit warns.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np
import numpy.typing as npt
from scipy import optimize

from .errors import ModelError

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


def _one_over_e_root() -> float:
    """x with exp(-x) (1 + x) = 1/e, by Newton's method (d/dx of the left side: -x exp(-x))."""
    x = 2.0
    for _ in range(50):
        step = (math.exp(-x) * (1.0 + x) - math.exp(-1.0)) / (-x * math.exp(-x))
        x -= step
        if abs(step) < 1e-15:
            break
    return x


#: x with exp(-x) (1 + x) = 1/e: tau* = X_1E / beta (2.1462).
X_1E = _one_over_e_root()
#: beta T below which sigma_u is not known to 10 % (1 sigma).
MIN_BETA_T = 125.0
#: The fit uses lags until the sample autocorrelation first drops below this.
FIT_RHO_END = 0.3
#: Variogram lags for the white noise: k dt up to VARIO_BETA_TAU / beta, at least 6, at most 40.
VARIO_BETA_TAU = 0.1


#: A confidence interval wider than this ratio (high / low) is not determined.
MAX_CI_RATIO = 100.0


def ci_determined(ci: tuple[float, float] | None) -> bool:
    """True for a finite interval 0 < low <= high with high / low <= MAX_CI_RATIO."""
    if ci is None:
        return False
    low, high = ci
    return math.isfinite(low) and math.isfinite(high) and 0.0 < low <= high <= MAX_CI_RATIO * low


@dataclass(frozen=True, slots=True)
class GaussMarkovParams:
    """Fitted parameters of one axis: what a filter configuration needs."""

    beta_per_s: float
    sigma_u_m: float
    white_sigma_m: float


@dataclass(frozen=True, slots=True)
class Autocovariance:
    """Gap-aware sample autocovariance at lags 0..K (lag k is k * dt_s seconds)."""

    dt_s: float
    acov_m2: FloatArray  # (K + 1,)
    pairs: FloatArray  # (K + 1,) number of sample pairs behind each lag
    samples: int  # number of present samples

    @property
    def lags_s(self) -> FloatArray:
        """Lags in seconds, (K + 1,)."""
        return np.arange(self.acov_m2.size, dtype=np.float64) * self.dt_s


@dataclass(frozen=True, slots=True)
class GaussMarkovFit:
    """Result of :func:`fit_gauss_markov` for one axis."""

    params: GaussMarkovParams
    tau_star_s: float | None  # measured 1/e crossing; None when the session never reaches it
    beta_1e_per_s: float | None  # X_1E / tau_star_s, the cross-check estimate
    sigma_w: float  # 2 beta^(3/2) sigma_u, m s^-3/2
    beta_ci_per_s: tuple[float, float]
    sigma_u_ci_m: tuple[float, float]
    ci_level: float
    fit_lags: int  # lags 1..fit_lags entered the fit
    duration_s: float  # span of the present samples
    warnings: tuple[str, ...]

    @property
    def beta_per_s(self) -> float:
        """Fitted beta, 1/s."""
        return self.params.beta_per_s

    @property
    def sigma_u_m(self) -> float:
        """Fitted sigma_u, m."""
        return self.params.sigma_u_m

    @property
    def white_sigma_m(self) -> float:
        """Fitted white-noise sigma, m."""
        return self.params.white_sigma_m


def gm_correlation(tau_s: npt.ArrayLike, beta_per_s: float) -> FloatArray:
    """rho(tau) = exp(-beta |tau|) (1 + beta |tau|), dimensionless."""
    x = beta_per_s * np.abs(np.asarray(tau_s, dtype=np.float64))
    return np.asarray(np.exp(-x) * (1.0 + x), dtype=np.float64)


def sample_autocovariance(
    y: FloatArray, valid: BoolArray, dt_s: float, max_lag: int
) -> Autocovariance:
    """Gap-aware autocovariance of ``y`` (m, regular grid, zero-mean) at lags 0..max_lag."""
    m = valid.astype(np.float64)
    x = np.where(valid, y, 0.0)
    n = x.size
    size = 1 << math.ceil(math.log2(2 * n))
    fx = np.fft.rfft(x, size)
    fm = np.fft.rfft(m, size)
    max_lag = min(max_lag, n - 1)
    prods = np.fft.irfft(fx * np.conj(fx), size)[: max_lag + 1]
    pairs = np.rint(np.fft.irfft(fm * np.conj(fm), size)[: max_lag + 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        acov = np.where(pairs > 0, prods / np.maximum(pairs, 1.0), np.nan)
    return Autocovariance(dt_s, acov, pairs, int(m.sum()))


def small_lag_variogram(y: FloatArray, valid: BoolArray, max_lag: int) -> FloatArray:
    """gamma(k) = mean of (y_(t+k) - y_t)^2 / 2 over present pairs, k = 1..max_lag (m^2)."""
    out = np.full(max_lag, np.nan)
    for k in range(1, max_lag + 1):
        both = valid[k:] & valid[:-k]
        if both.any():
            d = y[k:][both] - y[:-k][both]
            out[k - 1] = 0.5 * float(np.mean(d * d))
    return out


def white_noise_var(y: FloatArray, valid: BoolArray, dt_s: float, beta_guess_per_s: float) -> float:
    """sigma_v^2 (m^2): intercept of a + b k^2 + c k^3 + d k^4 fitted to the small-lag variogram.

    Lags k = 1..K with K dt about VARIO_BETA_TAU / beta (6 <= K <= 40). Clipped at 0.
    """
    k_max = int(np.clip(round(VARIO_BETA_TAU / (beta_guess_per_s * dt_s)), 6, 40))
    gamma = small_lag_variogram(y, valid, k_max)
    k = np.arange(1, k_max + 1, dtype=np.float64)
    ok = np.isfinite(gamma)
    if ok.sum() < 5:
        return 0.0
    design = np.column_stack([np.ones_like(k), k**2, k**3, k**4])[ok]
    coef, *_ = np.linalg.lstsq(design, gamma[ok], rcond=None)
    return max(float(coef[0]), 0.0)


def _first_crossing(rho: FloatArray, level: float) -> float | None:
    """Fractional lag where ``rho`` first falls below ``level`` (linear interpolation)."""
    below = np.flatnonzero(rho < level)
    if below.size == 0 or below[0] == 0:
        return None
    k = int(below[0])
    r0, r1 = float(rho[k - 1]), float(rho[k])
    return (k - 1) + (r0 - level) / (r0 - r1)


def _mean_bias(beta_per_s: float, acov: Autocovariance) -> float:
    """var(sample mean) / sigma_u^2 for the present-sample pattern (pair counts), all lags."""
    n = float(acov.samples)
    lags = acov.lags_s[1:]
    return float((n + 2.0 * np.sum(acov.pairs[1:] * gm_correlation(lags, beta_per_s))) / n**2)


def _bartlett_cov(r_full: FloatArray, lags: npt.NDArray[np.int64], pairs: FloatArray) -> FloatArray:
    """Bartlett's covariance of R^(k), k in ``lags``, from the model autocovariance.

    ``r_full`` holds R(0..M) with R(m) = 0 beyond M (M well past the correlation time).
    """
    m = r_full.size - 1
    two_sided = np.concatenate([r_full[:0:-1], r_full])  # R(-M..M)
    size = 1 << math.ceil(math.log2(2 * two_sided.size))
    f = np.fft.rfft(two_sided, size)
    c_full = np.fft.irfft(f * np.conj(f), size)  # C(d) at index d (d >= 0), circular
    d_max = 2 * int(lags.max())
    if d_max > 2 * m:
        raise ModelError("autocovariance support too short for Bartlett's formula")
    c = c_full[: d_max + 1]
    diff = np.abs(lags[:, None] - lags[None, :])
    summ = lags[:, None] + lags[None, :]
    norm = np.sqrt(pairs[lags][:, None] * pairs[lags][None, :])
    out: FloatArray = (c[diff] + c[summ]) / norm
    return out


def fit_gauss_markov(
    y: FloatArray,
    valid: BoolArray | None,
    dt_s: float,
    ci_level: float = 0.95,
) -> GaussMarkovFit:
    """Fit beta (1/s), sigma_u (m) and the white-noise sigma (m) to one axis.

    ``y`` (M,) is the error about the reference position on a regular grid of period ``dt_s``
    (s); ``valid`` (M,) marks present samples (None: all finite samples). Raises ModelError
    when the series is too short or has no correlation structure to fit.
    """
    if not 0.0 < ci_level < 1.0:
        raise ModelError(f"ci_level must lie in (0, 1), got {ci_level}")
    y = np.asarray(y, dtype=np.float64)
    ok = np.isfinite(y) if valid is None else np.asarray(valid, dtype=bool) & np.isfinite(y)
    present = np.flatnonzero(ok)
    if present.size < 50:
        raise ModelError(f"only {present.size} samples; a Gauss-Markov fit needs at least 50")
    duration_s = float(present[-1] - present[0]) * dt_s
    warnings: list[str] = []

    acov = sample_autocovariance(y, ok, dt_s, y.size - 1)
    r = acov.acov_m2
    # First pass: the 1/e crossing of the raw autocorrelation gives the scale of beta.
    raw_cross = _first_crossing(r / r[0], math.exp(-1.0))
    if raw_cross is None:
        raise ModelError("the sample autocorrelation never falls below 1/e: session too short")
    beta_guess = X_1E / (raw_cross * dt_s)
    white_var = white_noise_var(y, ok, dt_s, beta_guess)
    if white_var >= r[0]:
        raise ModelError("white noise explains the whole variance: no correlated error to fit")
    rho = r / (r[0] - white_var)
    cross = _first_crossing(rho, math.exp(-1.0))
    tau_star_s = None if cross is None else cross * dt_s
    beta_1e = None if tau_star_s is None else X_1E / tau_star_s

    end = _first_crossing(rho, FIT_RHO_END)
    fit_lags = math.ceil(end) if end is not None else int(np.flatnonzero(np.isfinite(r))[-1])
    fit_lags = max(fit_lags, 3)
    lags = np.arange(1, fit_lags + 1)
    target = r[lags]
    tau = lags * dt_s

    def shape(log_beta: float) -> FloatArray:
        beta = math.exp(log_beta)
        out: FloatArray = gm_correlation(tau, beta) - _mean_bias(beta, acov)
        return out

    def cost(log_beta: float) -> float:
        f = shape(log_beta)
        s2 = float(f @ target) / float(f @ f)
        resid = target - s2 * f
        return float(resid @ resid)

    centre = math.log(beta_1e if beta_1e is not None else beta_guess)
    res = optimize.minimize_scalar(
        cost,
        bounds=(centre - math.log(20.0), centre + math.log(20.0)),
        method="bounded",
        options={"xatol": 1e-7},
    )
    beta = math.exp(float(res.x))
    f = shape(float(res.x))
    s2 = float(f @ target) / float(f @ f)
    if s2 <= 0.0:
        raise ModelError("fitted sigma_u^2 is not positive: no Gauss-Markov structure")
    sigma_u = math.sqrt(s2)
    if abs(float(res.x) - centre) > math.log(20.0) - 1e-3:
        warnings.append("beta fit hit its search bound; the autocorrelation is not of this model")

    # Asymptotic covariance: sandwich with Bartlett's covariance of the sample autocovariance.
    support = int(min(y.size - 1, max(math.ceil(60.0 / (beta * dt_s)), 2 * fit_lags + 2)))
    r_model = s2 * gm_correlation(np.arange(support + 1) * dt_s, beta)
    r_model[0] += white_var
    sigma = _bartlett_cov(r_model, lags, acov.pairs)
    eps = 1e-6
    dfd = (shape(float(res.x) + eps) - shape(float(res.x) - eps)) / (2 * eps)
    jac = np.column_stack([s2 * dfd, s2 * f])  # d model / d (ln beta, ln sigma_u^2)
    bread = np.linalg.inv(jac.T @ jac)
    cov = bread @ jac.T @ sigma @ jac @ bread
    z = NormalDist().inv_cdf(0.5 + 0.5 * ci_level)
    se_log_beta = math.sqrt(max(float(cov[0, 0]), 0.0))
    se_log_sigma = 0.5 * math.sqrt(max(float(cov[1, 1]), 0.0))
    beta_ci = (beta * math.exp(-z * se_log_beta), beta * math.exp(z * se_log_beta))
    sigma_ci = (sigma_u * math.exp(-z * se_log_sigma), sigma_u * math.exp(z * se_log_sigma))

    beta_t = beta * duration_s
    if beta_t < MIN_BETA_T:
        warnings.append(
            f"session too short: beta*T = {beta_t:.0f} < {MIN_BETA_T:.0f}, so sigma_u is "
            f"uncertain by more than 10 % (about {50.0 * math.sqrt(5.0 / beta_t):.0f} %); "
            f"log for at least {MIN_BETA_T / beta / 3600.0:.1f} h"
        )
    if tau_star_s is None:
        warnings.append("the autocorrelation never crosses 1/e: no measured tau*")
    elif beta_1e is not None and not beta_ci[0] / 1.5 <= beta_1e <= beta_ci[1] * 1.5:
        warnings.append(
            f"the 1/e crossing implies beta = {beta_1e:.5f} 1/s, far from the fitted "
            f"{beta:.5f} 1/s: the autocorrelation does not have this model's shape"
        )
    return GaussMarkovFit(
        params=GaussMarkovParams(beta, sigma_u, math.sqrt(white_var)),
        tau_star_s=tau_star_s,
        beta_1e_per_s=beta_1e,
        sigma_w=2.0 * beta**1.5 * sigma_u,
        beta_ci_per_s=beta_ci,
        sigma_u_ci_m=sigma_ci,
        ci_level=ci_level,
        fit_lags=fit_lags,
        duration_s=duration_s,
        warnings=tuple(warnings),
    )
