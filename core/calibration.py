"""Error analysis of a static session (MODEL.md section 1): from fixes to per-axis models.

Steps, all pure computation:

1. :func:`regularise` puts the fixes on a regular time grid at the nominal rate (the median
   spacing of the time tags, unless given): each fix goes to the nearest grid slot, fixes that
   share a slot are averaged, empty slots are missing (never interpolated). Every later step
   is gap-aware: autocovariances divide by the number of present pairs per lag, AR fits use
   only complete windows, variograms only present pairs.
2. :func:`error_series` takes the reference position (the mean of all fixes in ECEF, or the
   per-coordinate ECEF median, which also drops gross outliers as missing) and expresses
   every fix as east/north/up at the reference (or ECEF x/y/z, the paper's axes).
3. :func:`calibrate_axis` fits the second-order Gauss-Markov model
   (:mod:`.gauss_markov_fit`) and scans AR(1..n_max) (:mod:`.ar_models`) on one axis: the
   paper's analysis.
4. :func:`calibrate_session` adds, per axis, the multi-scale fit on the structure function
   (:mod:`.error_structure`: single GM2 against slow GM2 + fast GM1/GM2, with the steps).

AR sampling period. White noise of sigma_v turns the sampled second-order process into an
ARMA process whose AR approximation needs many orders once sigma_v^2 is not small against
the one-step prediction error of u itself (it grows as dt^3; at 1 Hz it is 0.007-0.019 m^2
for the paper's Table 2 values, i.e. sigma_v of 0.08-0.14 m). At 1 Hz with sigma_v = 0.5 m
the exact FPE curve falls gently up to order 10 and has no knee at 2. By default the AR scan
therefore runs on the series subsampled by the smallest step m (period m dt) at which the
fitted white-noise variance is below WHITE_TO_AR2 times the AR(2) one-step prediction error
of u (computed from the fitted beta and sigma_u), within beta m dt <= MAX_BETA_PERIOD;
``ar_period_s`` overrides it (the fix period is the paper's literal choice). A knee at 2 at
that period is still a test: a first- or third-order process would show a knee at 1 or 3.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from .ar_models import (
    KNEE_LOG_DROP,
    ArScan,
    aic_min_order,
    ar_poles,
    dominant_pair,
    fit_ar_orders,
    fpe_knee,
)
from .error_structure import MultiScaleFit, fit_error_structure
from .errors import ModelError
from .frames import LocalFrame, ecef_to_geodetic, geodetic_to_ecef
from .gauss_markov_fit import (
    X_1E,
    Autocovariance,
    GaussMarkovFit,
    fit_gauss_markov,
    gm_correlation,
    sample_autocovariance,
)

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
ComplexArray = npt.NDArray[np.complex128]

#: Auto AR period: white-noise variance at most this fraction of u's AR(2) prediction error.
WHITE_TO_AR2 = 0.15
#: Auto AR period: at most this many correlation lengths (beta * period).
MAX_BETA_PERIOD = 0.5
#: Outlier rejection of the median reference: robust sigmas (1.4826 MAD) from the median.
OUTLIER_ROBUST_SIGMAS = 8.0

AXIS_NAMES = {"enu": ("east", "north", "up"), "ecef": ("x", "y", "z")}


@dataclass(frozen=True, slots=True)
class RegularSeries:
    """Values on a regular grid t0_s + i dt_s; ``valid[i]`` is False for a missing slot."""

    t0_s: float
    dt_s: float
    values: FloatArray  # (M, k)
    valid: BoolArray  # (M,)
    fixes: int  # fixes that went in
    merged: int  # fixes averaged into a slot another fix already held
    off_grid: int  # fixes more than dt/4 from their slot's time

    @property
    def missing(self) -> int:
        """Number of empty grid slots between the first and last fix."""
        return int(self.valid.size - np.count_nonzero(self.valid))


@dataclass(frozen=True, slots=True)
class ErrorSeries:
    """The per-axis error of every fix about the reference position, on the time grid."""

    frame: str  # "enu" or "ecef"
    axes: tuple[str, str, str]
    reference: tuple[float, float, float]  # lat_deg, lon_deg, alt_m (WGS84 ellipsoid)
    grid: RegularSeries  # values: (M, 3) metres
    outliers: int  # fixes dropped as gross outliers (median reference only)


@dataclass(frozen=True, slots=True)
class AxisCalibration:
    """Everything the error analysis finds on one axis."""

    name: str
    gm: GaussMarkovFit
    ar: ArScan
    ar_period_s: float
    fpe_knee_order: int
    aic_min_order: int
    pole_order: int
    poles: ComplexArray  # of AR(pole_order), by decreasing modulus
    dominant: ComplexArray  # (2,)
    autocov: Autocovariance  # sample autocovariance up to a few correlation times
    warnings: tuple[str, ...]


def _fit_grid(t: FloatArray, dt_s: float) -> tuple[float, float]:
    """Grid origin and period (s) fitted to sorted time tags by least squares.

    Each tag's slot is counted from its predecessor (the spacing rounded to whole periods of
    the first guess ``dt_s``), so jitter of under half a period never accumulates, and
    t = t0 + dt slot is fitted to all tags; a clean clock gives back ``dt_s`` exactly.
    """
    slot = np.concatenate([[0.0], np.cumsum(np.rint(np.diff(t) / dt_s))])
    if slot[-1] < 1.0:
        return float(t[0]), dt_s
    tt = t - t[0]
    ds = slot - slot.mean()
    slope = float(ds @ (tt - tt.mean()) / (ds @ ds))
    return float(t[0]) + float(tt.mean() - slope * slot.mean()), slope


def regularise(times_s: FloatArray, values: FloatArray, dt_s: float | None = None) -> RegularSeries:
    """Bin fixes (``times_s`` (N,), ``values`` (N, k)) onto a regular grid of period dt_s.

    ``dt_s`` defaults to the median spacing of the distinct time tags, refined (with the grid
    origin) by a least-squares fit to all tags (see :func:`_fit_grid`). Non-finite rows are
    ignored. Raises ModelError with fewer than two usable fixes.
    """
    t = np.asarray(times_s, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    if v.ndim == 1:
        v = v[:, None]
    good = np.isfinite(t) & np.isfinite(v).all(axis=1)
    t, v = t[good], v[good]
    if t.size < 2:
        raise ModelError(f"need at least two fixes with a time, got {t.size}")
    order = np.argsort(t, kind="stable")
    t, v = t[order], v[order]
    if dt_s is None:
        steps = np.diff(np.unique(t))
        if steps.size == 0:
            raise ModelError("all fixes carry the same time tag")
        dt_s = float(np.median(steps))
    if not dt_s > 0.0:
        raise ModelError(f"dt_s must be > 0, got {dt_s}")
    t0, dt_s = _fit_grid(t, dt_s)
    slot = np.rint((t - t0) / dt_s).astype(np.int64)
    off_grid = int(np.count_nonzero(np.abs((t - t0) / dt_s - slot) > 0.25))
    t0 += float(slot[0]) * dt_s
    slot -= slot[0]
    m = int(slot[-1]) + 1
    sums = np.zeros((m, v.shape[1]))
    counts = np.zeros(m)
    np.add.at(sums, slot, v)
    np.add.at(counts, slot, 1.0)
    valid = counts > 0
    out = np.full_like(sums, np.nan)
    out[valid] = sums[valid] / counts[valid, None]
    return RegularSeries(
        t0_s=t0,
        dt_s=dt_s,
        values=out,
        valid=valid,
        fixes=int(t.size),
        merged=int(t.size - np.count_nonzero(valid)),
        off_grid=off_grid,
    )


def error_series(
    times_s: Sequence[float] | FloatArray,
    lat_deg: Sequence[float] | FloatArray,
    lon_deg: Sequence[float] | FloatArray,
    alt_m: Sequence[float] | FloatArray,
    *,
    frame: str = "enu",
    reference: str = "mean",
    dt_s: float | None = None,
) -> ErrorSeries:
    """The error series of a static session (fixes: times (s), WGS84 lat/lon (deg), alt (m)).

    ``reference`` is "mean" (mean of all fixes in ECEF) or "median" (per-coordinate ECEF
    median; fixes farther than OUTLIER_ROBUST_SIGMAS robust sigmas from it on any axis are
    dropped as missing). ``frame`` is "enu" (east/north/up at the reference) or "ecef".
    """
    if frame not in AXIS_NAMES:
        raise ModelError(f"frame must be 'enu' or 'ecef', got {frame!r}")
    if reference not in ("mean", "median"):
        raise ModelError(f"reference must be 'mean' or 'median', got {reference!r}")
    t = np.asarray(times_s, dtype=np.float64)
    ecef = np.column_stack(geodetic_to_ecef(lat_deg, lon_deg, alt_m))
    good = np.isfinite(t) & np.isfinite(ecef).all(axis=1)
    t, ecef = t[good], ecef[good]
    if t.size < 2:
        raise ModelError(f"need at least two fixes with a position, got {t.size}")
    outliers = 0
    if reference == "mean":
        ref = ecef.mean(axis=0)
    else:
        ref = np.median(ecef, axis=0)
        dev = ecef - ref
        scale = 1.4826 * np.median(np.abs(dev), axis=0)
        keep = (np.abs(dev) <= OUTLIER_ROBUST_SIGMAS * np.maximum(scale, 1e-9)).all(axis=1)
        outliers = int(t.size - np.count_nonzero(keep))
        t, ecef = t[keep], ecef[keep]
    lat0, lon0, alt0 = (float(c) for c in ecef_to_geodetic(ref[0], ref[1], ref[2]))
    if frame == "enu":
        local = LocalFrame(lat0, lon0, alt0)
        err = np.column_stack(local.ecef_to_enu(ecef[:, 0], ecef[:, 1], ecef[:, 2]))
    else:
        err = ecef - ref
    names = AXIS_NAMES[frame]
    return ErrorSeries(
        frame=frame,
        axes=(names[0], names[1], names[2]),
        reference=(lat0, lon0, alt0),
        grid=regularise(t, err, dt_s),
        outliers=outliers,
    )


def ar2_prediction_var(beta_per_s: float, sigma_u_m: float, period_s: float) -> float:
    """One-step prediction error variance (m^2) of the best AR(2) predictor of u at a period."""
    rho = gm_correlation(np.array([period_s, 2.0 * period_s]), beta_per_s)
    r1, r2 = float(rho[0]), float(rho[1])
    det = 1.0 - r1 * r1
    a1 = r1 * (1.0 - r2) / det
    a2 = (r2 - r1 * r1) / det
    return sigma_u_m**2 * max(1.0 - a1 * r1 - a2 * r2, 0.0)


def auto_ar_step(fit: GaussMarkovFit, dt_s: float, samples: int, max_order: int) -> int:
    """Subsampling step for the AR scan (see the module docstring); 1 without white noise."""
    white_var = fit.white_sigma_m**2
    limit = max(1, int(MAX_BETA_PERIOD / (fit.beta_per_s * dt_s)))
    limit = max(1, min(limit, samples // (50 * (max_order + 1))))
    for m in range(1, limit + 1):
        if white_var <= WHITE_TO_AR2 * ar2_prediction_var(fit.beta_per_s, fit.sigma_u_m, m * dt_s):
            return m
    return limit


def calibrate_axis(
    name: str,
    y: FloatArray,
    valid: BoolArray,
    dt_s: float,
    *,
    max_order: int = 20,
    pole_order: int = 10,
    ar_period_s: float | None = None,
    ci_level: float = 0.95,
    knee_log_drop: float = KNEE_LOG_DROP,
) -> AxisCalibration:
    """Gauss-Markov fit and AR order scan of one axis (``y`` (M,) metres on a grid of dt_s).

    ``ar_period_s``: sampling period of the AR scan, a multiple of dt_s (None: automatic,
    see the module docstring). Raises ModelError when the series cannot support the fits.
    """
    if not 1 <= pole_order <= max_order:
        raise ModelError(f"pole_order must lie in 1..max_order, got {pole_order}")
    gm = fit_gauss_markov(y, valid, dt_s, ci_level)
    samples = int(np.count_nonzero(valid))
    warnings = list(gm.warnings)
    if ar_period_s is None:
        step = auto_ar_step(gm, dt_s, samples, max_order)
        achieved = ar2_prediction_var(gm.beta_per_s, gm.sigma_u_m, step * dt_s)
        if gm.white_sigma_m**2 > WHITE_TO_AR2 * achieved:
            warnings.append(
                f"white noise ({gm.white_sigma_m:.2f} m) masks the AR structure even at "
                f"{step * dt_s:g} s; the FPE knee is not a test of the model order here"
            )
    else:
        step = round(ar_period_s / dt_s)
        if step < 1 or abs(step * dt_s - ar_period_s) > 1e-6 * ar_period_s:
            raise ModelError(f"ar_period_s {ar_period_s} is not a multiple of dt_s {dt_s}")
    ar = fit_ar_orders(y[::step], valid[::step], max_order)
    poles = ar_poles(ar.fit(pole_order).coeffs)
    reach = 4.0 * (gm.tau_star_s or X_1E / gm.beta_per_s)
    autocov = sample_autocovariance(y, valid, dt_s, math.ceil(reach / dt_s))
    return AxisCalibration(
        name=name,
        gm=gm,
        ar=ar,
        ar_period_s=step * dt_s,
        fpe_knee_order=fpe_knee(ar, knee_log_drop),
        aic_min_order=aic_min_order(ar),
        pole_order=pole_order,
        poles=poles,
        dominant=dominant_pair(poles),
        autocov=autocov,
        warnings=tuple(warnings),
    )


@dataclass(frozen=True, slots=True)
class SessionCalibration:
    """The error analysis of a whole session: the error series and one result per axis."""

    errors: ErrorSeries
    axes: tuple[AxisCalibration, ...]
    structure: tuple[MultiScaleFit, ...] = ()  # per axis; empty when not asked for

    @property
    def epochs(self) -> int:
        """Fixes that entered the analysis."""
        return self.errors.grid.fixes

    @property
    def duration_s(self) -> float:
        """Time from the first to the last fix, s."""
        grid = self.errors.grid
        present = np.flatnonzero(grid.valid)
        return float(present[-1] - present[0]) * grid.dt_s


def calibrate_session(
    errors: ErrorSeries,
    *,
    max_order: int = 20,
    pole_order: int = 10,
    ar_period_s: float | None = None,
    ci_level: float = 0.95,
    on_axis: Callable[[int, str], None] | None = None,
    multiscale: bool = True,
) -> SessionCalibration:
    """:func:`calibrate_axis` on each axis of ``errors`` (and, with ``multiscale``,
    :func:`~.error_structure.fit_error_structure`); ``on_axis(i, name)`` before each."""
    grid = errors.grid
    results = []
    structure = []
    for i, name in enumerate(errors.axes):
        if on_axis is not None:
            on_axis(i, name)
        results.append(
            calibrate_axis(
                name,
                grid.values[:, i],
                grid.valid,
                grid.dt_s,
                max_order=max_order,
                pole_order=pole_order,
                ar_period_s=ar_period_s,
                ci_level=ci_level,
            )
        )
        if multiscale:
            structure.append(
                fit_error_structure(grid.values[:, i], grid.valid, grid.dt_s, ci_level)
            )
    return SessionCalibration(errors=errors, axes=tuple(results), structure=tuple(structure))
