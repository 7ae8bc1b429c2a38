"""Multi-scale fit of a static receiver's position error on its structure function.

One GM2 process (MODEL.md section 2, the paper's model, :mod:`.gauss_markov_fit`) does not
describe every receiver: a real error often has a slow part (an hour), a fast part (a
minute) and steps. This module fits, per axis, components whose sum is the error, and
picks the model the data support. The paper's analysis is left as it is.

Structure function (the variogram without its 1/2). For lag tau = k dt,
``D(tau) = E[(y(t + tau) - y(t))^2]``, estimated from every present pair,
``D^(tau) = mean over t of (y_(t+k) - y_t)^2``. It needs no reference position (the session
mean drops out of every difference, where it biases the autocovariance) and reaches lags of
hours. Of independent components the structure functions add up; for tau > 0:

* white noise, standard deviation sigma_p: ``D = 2 sigma_p^2``;
* GM1, correlation time T, sigma_f: ``D = 2 sigma_f^2 (1 - exp(-tau / T))``;
* GM2, rate beta, sigma_u (MODEL.md section 2):
  ``D = 2 sigma_u^2 (1 - exp(-beta tau) (1 + beta tau))``.

Models: ``gm2`` = white + GM2 (the paper's); ``gm2+gm1`` = white + slow GM2 + fast GM1;
``gm2+gm2`` = white + slow GM2 + fast GM2. The fast part's 1/e time T_f (GM1: T; GM2:
X_1E / beta_f) is fitted as ``theta = ln(T_f beta / X_1E) <= ln FAST_TO_SLOW_MAX``, so it
stays at most half the slow part's 1/e time X_1E / beta: the fast component is the faster.

Lags: log-spaced, LAGS_PER_DECADE per decade, from dt to MAX_LAG_FRACTION of the session
(beyond it fewer than 4 independent differences remain).

Fit: least squares on the logarithm, ``r_k = ln D^(tau_k) - ln D(tau_k; theta)``, theta the
logarithms of the parameters (positive by construction), every lag weighted alike. The log
makes the residual relative, so lags where D is 1e-4 m^2 and lags where it is 10 m^2 count
alike and a few large values at long lags cannot dominate; with log-spaced lags each decade
of lag weighs the same. That is the robust choice: weights from the Gaussian variance of
each lag (below) would give the first seconds, with their tens of thousands of pairs, all
the weight, and those are where a real receiver departs from any Gaussian model (the
MTK3339's output is quantised in 0.16-0.19 m steps). The model is linear in the variances
for given rates, so a grid of rates with non-negative least squares on relative residuals
(variable projection) gives the start; a bounded trust-region refinement (scipy
``least_squares``) follows on all log-parameters.

Uncertainty. For a Gaussian process of the fitted autocovariance R (white noise at lag 0),

    Cov(D^_i, D^_j) = 2 / (n_i n_j) sum_m N_ij(m) c_ij(m)^2,
    c_ij(m) = R(m + k_j - k_i) - R(m - k_i) - R(m + k_j) + R(m),

n_i the differences at lag k_i, N_ij(m) the pairs of differences m apart (gap-free counts,
scaled to the present pairs), and ``S_ij = Cov(ln D^_i, ln D^_j) = Cov(D^_i, D^_j) / (D_i
D_j)`` to first order. The parameters' covariance is the sandwich ``(J'J)^-1 J' S J
(J'J)^-1`` (J = d ln D / d theta; the off-diagonal terms of S matter, neighbouring lags
share most pairs), scaled up by ``max(1, (r'r / dof) / mean(diag S))`` when the model
leaves more residual than S explains (a real receiver always does at some lags).
Intervals are symmetric in the log. An interval wider than a factor MAX_CI_RATIO, or a
parameter at its bound, is *not determined* (None).

Choice: by Akaike's criterion on the generalised chi-square, ``AIC = r' S^-1 r + 2 p``,
every model scored against the same S: that of the multi-scale model whose own chi-square
is least (it nests the single GM2, so it describes either case; S is regularised by
clipping its eigenvalues at EIG_FLOOR times the largest). S carries the correlation of
neighbouring lags, so a single GM2 whose one realisation wanders at long lags is not taken
for two components, as a plain residual criterion does. The multi-scale model of least AIC
is chosen when it beats the single GM2 by more than AIC_MARGIN_SD standard deviations of
the chi-square itself, ``sqrt(2 dof)`` (S is a first-order Gaussian approximation, and on
simulated single GM2 sessions a plain "lower AIC" took a wandering realisation for a second
component in about one session in five, by 8-15), and all its parameters are determined;
otherwise the single GM2. ``rms_log`` reports the plain misfit.

Steps and the white-noise floor (:func:`measure_steps`). A normal step of the receiver is
the size of the one-epoch increment exceeded by one in STEP_QUANTILE_TAIL epochs,
``s_1 = quantile_(0.999) |y_(t+1) - y_t|``. The configured white noise is floored at
``s_1 / STEP_SIGMAS`` with ``STEP_SIGMAS = sqrt(2) z_(0.9995) = 4.65``: the white noise
that would by itself make steps of that size as often (an increment of white noise of
sigma_p has sigma sqrt(2) sigma_p). A receiver whose white noise is Gaussian keeps about
its fitted value (the floor adds what the correlated parts put into one epoch's increment,
D_corr(dt) / 2, in quadrature); one that moves in steps (the MTK3339's NMEA is
quantised in 0.16-0.19 m, and the fit finds 1.5-2 cm of white noise) gets the R that makes
its normal step a 0.999-quantile event rather than a 20-sigma one.

The larger steps (satellite-set changes, smoothed by the receiver over a few epochs) are
counted on increments over STEP_WINDOW_S: runs of increments beyond STEP_EXCESS_SIGMAS
times the chosen model's sqrt(D(window)) (a Gaussian increment exceeds 5 sigma once in 1.7
million), and beyond STEP_OVER_NORMAL normal steps s_1 (so that a quantised output's single
quanta never count), are steps, one per run, its size the run's largest increment; their
RMS is ``step_sigma_m`` and the present time over their number ``step_interval_s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np
import numpy.typing as npt
from scipy import optimize

from .errors import ModelError
from .gauss_markov_fit import MAX_CI_RATIO, X_1E, gm_correlation

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

#: Log-spaced lags per decade.
LAGS_PER_DECADE = 8
#: The longest lag, as a fraction of the session (beyond, fewer than 4 independent pairs).
MAX_LAG_FRACTION = 0.25
#: A normal step is exceeded by one increment in this many (the 0.999 quantile).
STEP_QUANTILE_TAIL = 1000
#: The white-noise floor is the normal step over this: sqrt(2) z_(1 - 0.5 / tail) = 4.65.
STEP_SIGMAS = math.sqrt(2.0) * NormalDist().inv_cdf(1.0 - 0.5 / STEP_QUANTILE_TAIL)
#: Window of the increments on which larger steps are counted, s.
STEP_WINDOW_S = 10.0
#: An increment beyond this many model sigmas over the window is a step...
STEP_EXCESS_SIGMAS = 5.0
#: ... and beyond this many normal (1-epoch) steps.
STEP_OVER_NORMAL = 3.0
#: Eigenvalue floor of the lag covariance, relative to its largest eigenvalue.
EIG_FLOOR = 1e-9
#: The multi-scale model must lower the AIC by this many sqrt(2 dof) (module docstring).
AIC_MARGIN_SD = 4.0
#: Model names.
SINGLE = "gm2"
MULTI = "gm2+gm1"
MULTI2 = "gm2+gm2"
MODELS = (SINGLE, MULTI, MULTI2)


@dataclass(frozen=True, slots=True)
class StructureFunction:
    """Sample structure function D^(tau) (m^2) at log-spaced lags (s), with pair counts."""

    dt_s: float
    lags: npt.NDArray[np.int64]  # (K,) lags in samples
    d_m2: FloatArray  # (K,)
    pairs: FloatArray  # (K,) present pairs per lag
    samples: int  # grid slots, present or not

    @property
    def lags_s(self) -> FloatArray:
        """Lags in seconds, (K,)."""
        return self.lags.astype(np.float64) * self.dt_s


@dataclass(frozen=True, slots=True)
class ErrorComponents:
    """The error of one axis as components; ``fast_*`` None for the single-GM2 model."""

    white_sigma_m: float
    beta_per_s: float
    sigma_u_m: float
    fast_tau_s: float | None = None  # the fast part's 1/e correlation time, s
    fast_sigma_m: float | None = None
    fast_order: int = 1  # 1: GM1, rate 1/fast_tau; 2: GM2, beta = X_1E / fast_tau

    def _fast_correlation(self, tau: FloatArray) -> FloatArray:
        if self.fast_tau_s is None:
            return np.zeros_like(tau)
        if self.fast_order == 2:
            return gm_correlation(tau, X_1E / self.fast_tau_s)
        return np.asarray(np.exp(-np.abs(tau) / self.fast_tau_s), dtype=np.float64)

    def structure(self, tau_s: npt.ArrayLike) -> FloatArray:
        """D(tau) in m^2 for tau > 0 (the equations of the module docstring)."""
        tau = np.asarray(tau_s, dtype=np.float64)
        d = 2.0 * self.white_sigma_m**2 + 2.0 * self.sigma_u_m**2 * (
            1.0 - gm_correlation(tau, self.beta_per_s)
        )
        if self.fast_tau_s is not None and self.fast_sigma_m is not None:
            d = d + 2.0 * self.fast_sigma_m**2 * (1.0 - self._fast_correlation(tau))
        return np.asarray(d, dtype=np.float64)

    def autocovariance(self, lags_s: FloatArray) -> FloatArray:
        """R(tau) in m^2 at lags >= 0 (white noise at lag 0 only)."""
        r = self.sigma_u_m**2 * gm_correlation(lags_s, self.beta_per_s)
        if self.fast_tau_s is not None and self.fast_sigma_m is not None:
            r = r + self.fast_sigma_m**2 * self._fast_correlation(lags_s)
        r = np.asarray(r, dtype=np.float64)
        r[lags_s == 0.0] += self.white_sigma_m**2
        return r


@dataclass(frozen=True, slots=True)
class Estimate:
    """One fitted parameter, with its interval (None: not determined) at ``ci_level``."""

    name: str
    value: float
    ci: tuple[float, float] | None
    se_log: float  # standard error of ln(value); inf when not determined


@dataclass(frozen=True, slots=True)
class StructureFit:
    """One model fitted to a structure function."""

    model: str  # one of MODELS
    components: ErrorComponents
    estimates: tuple[Estimate, ...]
    chi2: float  # generalised chi-square against the common S (module docstring)
    dof: int  # lags - parameters
    aic: float  # chi2 + 2 p
    rms_log: float  # RMS of the log residuals (0.1: the model is off by 10 % on average)
    ci_level: float

    def estimate(self, name: str) -> Estimate:
        """The estimate called ``name``."""
        for e in self.estimates:
            if e.name == name:
                return e
        raise KeyError(name)

    @property
    def determined(self) -> bool:
        """True when every interval is determined."""
        return all(e.ci is not None for e in self.estimates)


@dataclass(frozen=True, slots=True)
class StepStats:
    """Steps of one axis (:func:`measure_steps`); lengths in m, times in s."""

    step_1s_m: float  # the normal 1-epoch step: the 0.999 quantile of |increment|
    white_floor_m: float  # step_1s_m / STEP_SIGMAS
    window_s: float
    count: int  # steps over the window
    step_sigma_m: float | None  # RMS of those steps (None without any)
    step_interval_s: float | None  # session length / count


@dataclass(frozen=True, slots=True)
class MultiScaleFit:
    """The error structure of one axis: every model's fit, the chosen one, and the steps."""

    structure: StructureFunction
    fits: tuple[StructureFit, ...]  # SINGLE first, then the multi-scale models that ran
    chosen: StructureFit
    steps: StepStats
    warnings: tuple[str, ...]

    @property
    def single(self) -> StructureFit:
        """The single-GM2 fit."""
        return self.fits[0]


def log_lags(samples: int, per_decade: int = LAGS_PER_DECADE) -> npt.NDArray[np.int64]:
    """Distinct integer lags, log-spaced from 1 to MAX_LAG_FRACTION * samples."""
    top = max(2, int(MAX_LAG_FRACTION * samples))
    count = max(2, round(per_decade * math.log10(top)) + 1)
    return np.unique(np.rint(np.logspace(0.0, math.log10(top), count)).astype(np.int64))


def structure_function(
    y: FloatArray, valid: BoolArray, dt_s: float, lags: npt.NDArray[np.int64] | None = None
) -> StructureFunction:
    """D^ of ``y`` (M,) metres on a regular grid of ``dt_s`` with ``valid`` (M,) slots."""
    y = np.asarray(y, dtype=np.float64)
    ok = np.asarray(valid, dtype=bool) & np.isfinite(y)
    if lags is None:
        lags = log_lags(y.size)
    lags = lags[lags < y.size]
    x = np.where(ok, y, 0.0)
    d = np.empty(lags.size)
    pairs = np.empty(lags.size)
    for i, k in enumerate(lags):
        both = ok[k:] & ok[:-k]
        n = int(np.count_nonzero(both))
        diff = (x[k:] - x[:-k])[both]
        pairs[i] = n
        d[i] = float(np.einsum("i,i->", diff, diff)) / n if n else np.nan
    keep = (pairs > 0) & (d > 0.0)
    return StructureFunction(dt_s, lags[keep], d[keep], pairs[keep], int(y.size))


def _lag_covariance(sf: StructureFunction, comp: ErrorComponents) -> FloatArray:
    """Covariance (K, K) of ln D^ at the lags for a Gaussian process of ``comp``."""
    n = sf.samples
    off = n + 2 * int(sf.lags.max())
    r = comp.autocovariance(np.arange(off + 1, dtype=np.float64) * sf.dt_s)
    two_sided = np.concatenate([r[:0:-1], r])  # R(m) at index m + off, |m| <= off
    # R of these models falls monotonically: beyond R < 1e-12 R(0) (plus the lags), c_ij
    # and its square are below rounding, so the sums stop there
    small = np.flatnonzero(np.abs(r[1:]) < 1e-12 * r[0])
    reach = (int(small[0]) + 1 if small.size else off) + 2 * int(sf.lags.max())
    d_model = comp.structure(sf.lags_s)
    size = sf.lags.size
    cov = np.empty((size, size))
    for i in range(size):
        ki = int(sf.lags[i])
        ni = n - ki
        for j in range(i, size):
            kj = int(sf.lags[j])
            nj = n - kj
            m0, m1 = max(1 - ni, -reach), min(nj, reach)  # differences m apart: -ni < m < nj

            def at(shift: int, m0: int = m0, m1: int = m1) -> FloatArray:
                out: FloatArray = two_sided[m0 + shift + off : m1 + shift + off]
                return out

            m = np.arange(m0, m1)
            counts = np.minimum(ni, nj - m) - np.maximum(0, -m)
            c = at(kj - ki) - at(-ki) - at(kj) + at(0)
            # the present pairs stand in for the gap-free counts (exact without gaps)
            # einsum, not a BLAS dot: a threaded BLAS costs 100x on short vectors under load
            total = 2.0 * float(np.einsum("i,i,i->", counts, c, c)) / (sf.pairs[i] * sf.pairs[j])
            cov[i, j] = cov[j, i] = total / (d_model[i] * d_model[j])
    return cov


#: The fast GM1's time is fitted relative to the slow GM2's 1/e time: theta_3 =
#: ln(T beta / X_1E) <= ln FAST_TO_SLOW_MAX keeps the fast component the faster one.
FAST_TO_SLOW_MAX = 0.5


def _log_params(model: str, theta: FloatArray) -> tuple[FloatArray, FloatArray]:
    """ln of the named parameters (_NAMES order) and the Jacobian d ln params / d theta."""
    jac = np.eye(theta.size)
    logs = theta.copy()
    if model != SINGLE:
        logs[3] = math.log(X_1E) - theta[1] + theta[3]
        jac[3, 1] = -1.0
    return logs, jac


def _components(model: str, theta: FloatArray) -> ErrorComponents:
    e = np.exp(_log_params(model, theta)[0])
    if model == SINGLE:
        return ErrorComponents(float(e[0]), float(e[1]), float(e[2]))
    order = 2 if model == MULTI2 else 1
    return ErrorComponents(
        float(e[0]), float(e[1]), float(e[2]), float(e[3]), float(e[4]), fast_order=order
    )


_NAMES = {
    SINGLE: ("white_sigma_m", "beta_per_s", "sigma_u_m"),
    MULTI: ("white_sigma_m", "beta_per_s", "sigma_u_m", "fast_tau_s", "fast_sigma_m"),
    MULTI2: ("white_sigma_m", "beta_per_s", "sigma_u_m", "fast_tau_s", "fast_sigma_m"),
}


def _basis(model: str, tau: FloatArray, beta: float, fast_tau: float) -> FloatArray:
    """Columns of D per unit variance: white, GM2 (and GM1)."""
    cols = [np.full_like(tau, 2.0), 2.0 * (1.0 - gm_correlation(tau, beta))]
    if model == MULTI:
        cols.append(2.0 * -np.expm1(-tau / fast_tau))
    elif model == MULTI2:
        cols.append(2.0 * (1.0 - gm_correlation(tau, X_1E / fast_tau)))
    return np.column_stack(cols)


def _start(model: str, sf: StructureFunction, weights: FloatArray) -> FloatArray | None:
    """Start values by variable projection on a grid of rates (NNLS on relative residuals)."""
    tau = sf.lags_s
    span = float(tau[-1]) / MAX_LAG_FRACTION
    betas = np.logspace(math.log10(0.3 / span), math.log10(1.0 / sf.dt_s), 28)
    fast_taus = np.logspace(math.log10(sf.dt_s), math.log10(span / 4.0), 24)
    w = np.sqrt(weights) / sf.d_m2
    best: tuple[float, FloatArray] | None = None
    for beta in betas:
        for fast_tau in fast_taus if model != SINGLE else (0.0,):
            if model != SINGLE and fast_tau >= FAST_TO_SLOW_MAX * X_1E / beta:
                continue
            basis = _basis(model, tau, float(beta), float(fast_tau))
            amp, resid = optimize.nnls(basis * w[:, None], sf.d_m2 * w)
            if best is None or resid < best[0]:
                rates = [beta] if model == SINGLE else [beta, fast_tau]
                best = (float(resid), np.array([*amp, *rates]))
    if best is None:
        return None
    p = best[1]
    tiny = 1e-6 * float(np.sqrt(sf.d_m2.max()))
    sig = np.sqrt(np.maximum(p[: (2 if model == SINGLE else 3)], tiny**2))
    if model == SINGLE:
        start = np.array([sig[0], p[2], sig[1]])
    else:
        start = np.array([sig[0], p[3], sig[1], p[4] * p[3] / X_1E, sig[2]])
    out: FloatArray = np.log(start)
    return out


def _bounds(model: str, sf: StructureFunction) -> tuple[FloatArray, FloatArray]:
    span = float(sf.lags_s[-1]) / MAX_LAG_FRACTION
    scale = math.sqrt(float(sf.d_m2.max()))
    lo = [math.log(1e-7 * scale), math.log(0.01 / span), math.log(1e-7 * scale)]
    hi = [math.log(10.0 * scale), math.log(10.0 / sf.dt_s), math.log(10.0 * scale)]
    if model != SINGLE:
        lo += [math.log(1e-6), math.log(1e-7 * scale)]
        hi += [math.log(FAST_TO_SLOW_MAX), math.log(10.0 * scale)]
    return np.array(lo), np.array(hi)


def _refine(
    model: str, sf: StructureFunction, theta0: FloatArray, weights: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Weighted log least squares from ``theta0``: (theta, Jacobian of ln D at theta, (K, p))."""
    lo, hi = _bounds(model, sf)
    theta0 = np.clip(theta0, lo + 1e-9, hi - 1e-9)
    sw = np.sqrt(weights)
    target = np.log(sf.d_m2)

    def resid(theta: FloatArray) -> FloatArray:
        out: FloatArray = sw * (target - np.log(_components(model, theta).structure(sf.lags_s)))
        return out

    res = optimize.least_squares(resid, theta0, bounds=(lo, hi), x_scale=1.0, method="trf")
    theta = np.asarray(res.x, dtype=np.float64)
    jac = -np.asarray(res.jac, dtype=np.float64) / sw[:, None]
    return theta, jac


def _gls_chi2(resid: FloatArray, cov: FloatArray) -> float:
    """r' S^-1 r with S's eigenvalues clipped at EIG_FLOOR times the largest."""
    vals, vecs = np.linalg.eigh(cov)
    vals = np.maximum(vals, EIG_FLOOR * float(vals.max()))
    z = vecs.T @ resid
    return float(np.sum(z * z / vals))


@dataclass(frozen=True, slots=True)
class _Fitted:
    theta: FloatArray  # the fitted log-parameters
    cov_theta: FloatArray  # their covariance
    resid: FloatArray  # log residuals at the lags
    cov_lags: FloatArray  # S of the module docstring, at this model


def _fit_model(model: str, sf: StructureFunction) -> _Fitted | None:
    """The log least-squares fit of ``model`` and its sandwich covariance."""
    weights = np.ones_like(sf.lags_s)  # every log-spaced lag alike (module docstring)
    theta0 = _start(model, sf, weights)
    if theta0 is None:
        return None
    theta, jac = _refine(model, sf, theta0, weights)
    comp = _components(model, theta)
    cov_lags = _lag_covariance(sf, comp)
    resid = np.log(sf.d_m2) - np.log(comp.structure(sf.lags_s))
    bread = np.linalg.pinv(jac.T @ jac)
    cov_theta = bread @ (jac.T @ cov_lags @ jac) @ bread
    dof = max(1, sf.lags.size - theta.size)
    scale = max(1.0, float(resid @ resid) / dof / float(np.mean(np.diag(cov_lags))))
    return _Fitted(theta, cov_theta * scale, resid, cov_lags)


def _estimates(
    model: str, theta: FloatArray, cov: FloatArray, sf: StructureFunction, ci_level: float
) -> tuple[Estimate, ...]:
    z = NormalDist().inv_cdf(0.5 + 0.5 * ci_level)
    lo, hi = _bounds(model, sf)
    logs, jac = _log_params(model, theta)
    cov = jac @ cov @ jac.T
    bound = (theta - lo < 1e-3) | (hi - theta < 1e-3)
    out = []
    for i, name in enumerate(_NAMES[model]):
        se = math.sqrt(max(float(cov[i, i]), 0.0))
        value = math.exp(float(logs[i]))
        at_bound = bool(bound[i] or (jac[i, 1] != 0.0 and bound[1]))
        ci: tuple[float, float] | None = None
        if not at_bound and math.isfinite(se) and 2.0 * z * se <= math.log(MAX_CI_RATIO):
            ci = (value * math.exp(-z * se), value * math.exp(z * se))
        else:
            se = math.inf
        out.append(Estimate(name, value, ci, se))
    return tuple(out)


def fit_error_structure(
    y: FloatArray, valid: BoolArray, dt_s: float, ci_level: float = 0.95
) -> MultiScaleFit:
    """Fit white + GM2 and white + GM1 + GM2 to one axis, choose, and measure its steps.

    ``y`` (M,) is the error (m) on a regular grid of period ``dt_s`` (s) with ``valid``
    (M,) marking present slots. Raises ModelError when the session cannot support a fit.
    """
    if not 0.0 < ci_level < 1.0:
        raise ModelError(f"ci_level must lie in (0, 1), got {ci_level}")
    sf = structure_function(y, valid, dt_s)
    if sf.lags.size < 8:
        raise ModelError(
            f"only {sf.lags.size} usable lags for the structure function; it needs 8 "
            f"(a session of at least {math.ceil(40 / MAX_LAG_FRACTION) * dt_s:g} s)"
        )
    warnings: list[str] = []
    fits: dict[str, _Fitted] = {}
    for model in MODELS:
        if model != SINGLE and sf.lags.size < 12:
            warnings.append("too few lags for a multi-scale model: single GM2 only")
            break
        found = _fit_model(model, sf)
        if found is not None:
            fits[model] = found
    if SINGLE not in fits:
        raise ModelError("no Gauss-Markov structure to fit")
    multis = [f for m, f in fits.items() if m != SINGLE] or [fits[SINGLE]]
    common = min(multis, key=lambda f: _gls_chi2(f.resid, f.cov_lags)).cov_lags
    results: list[StructureFit] = []
    for model, fitted in fits.items():
        p = fitted.theta.size
        chi2 = _gls_chi2(fitted.resid, common)
        results.append(
            StructureFit(
                model=model,
                components=_components(model, fitted.theta),
                estimates=_estimates(model, fitted.theta, fitted.cov_theta, sf, ci_level),
                chi2=chi2,
                dof=sf.lags.size - p,
                aic=chi2 + 2.0 * p,
                rms_log=float(np.sqrt(np.mean(fitted.resid**2))),
                ci_level=ci_level,
            )
        )
    chosen = results[0]
    bar = chosen.aic - AIC_MARGIN_SD * math.sqrt(2.0 * chosen.dof)
    for fit in sorted(results[1:], key=lambda f: f.aic):
        if fit.aic < bar and fit.determined:
            chosen = fit
            break
        if fit.aic < bar:
            warnings.append(
                f"model {fit.model} fits better (AIC {fit.aic:.1f} against {chosen.aic:.1f}) "
                "but not all its parameters are determined"
            )
    steps = measure_steps(y, valid, dt_s, chosen.components)
    return MultiScaleFit(sf, tuple(results), chosen, steps, tuple(warnings))


def measure_steps(
    y: FloatArray, valid: BoolArray, dt_s: float, components: ErrorComponents
) -> StepStats:
    """The normal 1-epoch step, the white-noise floor and the larger steps (module docstring)."""
    y = np.asarray(y, dtype=np.float64)
    ok = np.asarray(valid, dtype=bool) & np.isfinite(y)
    both = ok[1:] & ok[:-1]
    inc = np.abs(y[1:] - y[:-1])[both]
    if inc.size == 0:
        raise ModelError("no consecutive epochs: cannot measure the steps")
    step_1s = float(np.quantile(inc, 1.0 - 1.0 / STEP_QUANTILE_TAIL))
    k = max(1, round(STEP_WINDOW_S / dt_s))
    sigma = math.sqrt(float(components.structure(np.array([k * dt_s]))[0]))
    big = np.zeros(max(y.size - k, 0), dtype=bool)
    sizes: list[float] = []
    if y.size > k:
        both_k = ok[k:] & ok[:-k]
        d = np.where(both_k, y[k:] - y[:-k], 0.0)
        threshold = max(STEP_EXCESS_SIGMAS * sigma, STEP_OVER_NORMAL * step_1s)
        big = both_k & (np.abs(d) > threshold)
        # one step per run of exceeding windows: its largest increment
        edges = np.flatnonzero(np.diff(np.concatenate([[0], big.astype(np.int8), [0]])))
        for start, end in zip(edges[::2], edges[1::2], strict=True):
            sizes.append(float(np.max(np.abs(d[start:end]))))
    duration_s = float(np.count_nonzero(ok)) * dt_s
    count = len(sizes)
    return StepStats(
        step_1s_m=step_1s,
        white_floor_m=step_1s / STEP_SIGMAS,
        window_s=k * dt_s,
        count=count,
        step_sigma_m=math.sqrt(float(np.mean(np.square(sizes)))) if count else None,
        step_interval_s=duration_s / count if count else None,
    )
