"""The self-calibrating error model: learn beta and sigma_u of each axis while the filter runs.

A new user has no static session to calibrate from. :class:`AdaptiveFilter` runs a
:class:`~markovgps.core.kalman.KalmanBank` from a prior error model (configured, calibrated,
or :data:`DEFAULT_PRIOR_ERRORS`) and, beside it, an estimator that cannot make it diverge:

* **Lag sums** (:class:`LagSums`): every fix (the gate's rejections too: a wrong model's
  gate must not starve its own correction; gross outliers are screened by a one-slot jump
  test of JUMP_SIGMAS instead) goes into a grid of ``grid_s`` slots; for a fixed set of lags
  (log-spaced, 1 slot .. ``max_lag_s``) the sums of squared differences and their pair
  counts accumulate over the whole run, i.e. the sample variogram
  gamma(tau) = E[(y(t + tau) - y(t))^2] / 2 of each axis. The work is done in blocks
  (BLOCK_SLOTS slots at a time, vectorised), so an epoch only writes one row. Gaps are
  missing slots: pairs are counted only where both slots hold a fix. Memory is bounded
  (the history of the longest lag plus a block).
* **What is fitted** (the moving-antenna pitfall): the raw fix is y = x + u + v; its
  variogram holds the antenna's own motion, which a static fit reads as error. With a
  Doppler velocity (white error, independent of u; the daemon's default,
  ``VelocityModel.DOPPLER``) the motion is removed without the filter: y = fix - the
  displacement dead-reckoned from the measured velocities (trapezoid rule). The velocity
  noise then adds sigma_vel^2 dt_fix tau / 2 to gamma(tau), which is known from R and
  subtracted. The series never depends on the filter's estimates, so a wrong model cannot
  feed itself. An epoch without a velocity breaks the dead reckoning: lags across it are
  lost. With the paper's velocity model (velocity = x' + u') the velocity carries u' and
  cannot be used: the raw fixes are fitted, which is right for a static or quasi-static
  antenna only (the simulation study measures both, see core/studies/adaptive_study.py).
* **Fit** (:func:`fit_variogram`), per axis: gamma(tau) = s_v^2 + sigma_u^2 (1 - rho(tau)),
  rho(tau) = exp(-beta tau) (1 + beta tau) (MODEL.md section 2), weighted least squares with
  relative weights over the lags up to ``FIT_BETA_TAU / beta`` (and FIT_SPAN_FRACTION of the
  data span): s_v^2 and sigma_u^2 in closed form, ln beta on a grid over the allowed range
  with a parabolic refinement; two passes (the second with model weights and the refitted
  lag range). The variogram needs no reference position, so the unknown mean costs nothing.
* **Uncertainty**: the standard errors of ln beta and ln sigma_u are the Cramer-Rao bound of
  the Whittle likelihood for the fitted spectrum S(w) = 4 beta^3 sigma_u^2 / (w^2 + beta^2)^2
  + s_v^2 dt over the data (:func:`whittle_log_se`). The estimator's own spread is somewhat
  larger (about 1.1-1.5x the bound at 6 h in the study).
* **Schedule**: the first fit after ``first_fit_s`` (5 min), then at intervals that double
  up to ``refit_every_s`` (10, 20, 30, 40 ... min). Results are clipped to
  ``beta_range_per_s`` and ``sigma_u_range_m``. An axis's model is swapped only when beta
  or sigma_u moved by more than ``hysteresis`` (relative, 10 %).
* **Swap** (:meth:`AdaptiveFilter.swap_errors`): within ``replay_s`` (20 min) of the start
  the logged epochs are re-filtered from the prior with the new model (a few hundred steps;
  a state made with a far-off prior would otherwise linger for an hour). Later, a new
  KalmanBank keeps x and P, except that variance is added to P only along the direction
  x - u of each changed axis, which trades the position against the error and leaves the
  measured sum x + u untouched (:func:`widen_for_swap`). The amount scales the position
  variance by the ratio of the new and the old model's position variances at the same epoch
  of a regular run (each model's Riccati recursion from the prior, evaluated for any epoch
  count by doubling, :func:`~markovgps.core.riccati.riccati_position_var`); a smaller
  ratio removes nothing.

Pure computation (numpy only).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .design import AxisDesign, BankDesign, VelocityModel
from .errors import ModelError
from .kalman import KalmanBank, StepReport
from .models import ErrorModel
from .riccati import riccati_position_var

FloatArray = NDArray[np.float64]

#: The fit uses lags up to this many 1/beta (rho(3) = 0.2).
FIT_BETA_TAU = 3.0
#: ... and at most this fraction of the data span.
FIT_SPAN_FRACTION = 0.25
#: Lags with fewer pairs are left out of the fit.
MIN_PAIRS = 30
#: Points of the ln beta grid of the fit.
BETA_GRID_POINTS = 128
#: A fix whose one-slot jump exceeds this many sigmas of the lag-1 spread is left out.
JUMP_SIGMAS = 8.0
#: Dead reckoning does not integrate the velocity across a longer interval (s).
MAX_DEAD_RECKONING_STEP_S = 5.0
#: Slots processed per block of the lag sums.
BLOCK_SLOTS = 256

#: A default prior for a modern single-frequency receiver with SBAS (our guess, not a
#: measurement: about 1.5 m horizontal and 3 m vertical, correlation time 1/beta = 200 s).
#: Any calibrated or configured model is a better start; the estimator corrects either.
DEFAULT_PRIOR_ERRORS = (
    ErrorModel(0.005, 1.5),
    ErrorModel(0.005, 1.5),
    ErrorModel(0.005, 3.0),
)

_STATE_VERSION = 1


@dataclass(frozen=True, slots=True)
class AdaptiveConfig:
    """Settings of the estimator (times in s, rates in 1/s, sigmas in m).

    ``replay_s``: the epochs of the first ``replay_s`` of a run are kept; a swap within that
    time re-filters them with the new model instead of keeping the state (the prior's
    estimate is still poor then, and the state would carry it for an hour).
    ``freeze_speed_mps``: without motion compensation, the estimator pauses while the
    filter's speed estimate |x'| exceeds this (pairs across a pause are dropped): raw fixes
    of a moving antenna would be read as error.
    ``compensate_motion``: fit on fix minus the Doppler dead-reckoned displacement (True), on
    the raw fixes (False), or decide by the bank's velocity model (None: True for Doppler).
    """

    grid_s: float = 1.0
    first_fit_s: float = 300.0
    refit_every_s: float = 600.0
    hysteresis: float = 0.10
    beta_range_per_s: tuple[float, float] = (1.0e-3, 0.5)
    sigma_u_range_m: tuple[float, float] = (0.05, 1000.0)
    max_lag_s: float = 3000.0
    lag_count: int = 64
    compensate_motion: bool | None = None
    replay_s: float = 1200.0
    freeze_speed_mps: float = 0.15

    def __post_init__(self) -> None:
        lo_b, hi_b = self.beta_range_per_s
        lo_s, hi_s = self.sigma_u_range_m
        if not (self.grid_s > 0.0 and 0.0 < lo_b < hi_b and 0.0 < lo_s < hi_s):
            raise ModelError(f"invalid adaptive configuration: {self!r}")
        if not (self.first_fit_s > 0.0 and self.refit_every_s > 0.0 and self.hysteresis >= 0.0):
            raise ModelError(f"invalid adaptive schedule: {self!r}")
        if not (self.lag_count >= 4 and self.max_lag_s >= 4 * self.grid_s):
            raise ModelError(f"the variogram needs at least 4 lags: {self!r}")


@dataclass(frozen=True, slots=True)
class AxisEstimate:
    """The learned error model of one axis and its uncertainty.

    ``beta_log_se`` and ``sigma_u_log_se`` are standard errors of ln beta and ln sigma_u
    (about relative standard errors); ``inf`` while nothing has been fitted.
    """

    beta_per_s: float
    sigma_u_m: float
    white_sigma_m: float
    beta_log_se: float
    sigma_u_log_se: float

    @property
    def error_model(self) -> ErrorModel:
        """The estimate as a filter model."""
        return ErrorModel(self.beta_per_s, self.sigma_u_m)


@dataclass(frozen=True, slots=True)
class LearnedModel:
    """What the estimator knows now: latest estimates, the models in use, and counters.

    ``span_s`` is the time covered by the fixes behind the estimates; ``fits`` counts
    refits, ``swaps`` model changes of the filter (any axis); ``frozen``: the estimator
    pauses now because the antenna moves (raw-fix fitting only).
    """

    estimates: tuple[AxisEstimate, ...]
    in_use: tuple[ErrorModel, ...]
    span_s: float
    fits: int
    swaps: int
    frozen: bool = False

    @property
    def fitted(self) -> bool:
        """True once at least one fit has succeeded."""
        return self.fits > 0


# --------------------------------------------------------------------------
# Lag sums (the running variogram)
# --------------------------------------------------------------------------


class LagSums:
    """Running sums of squared differences at fixed lags, per axis, over a slot grid.

    ``lags`` (L,) are in slots of ``grid_s`` seconds. Memory is bounded: the history of
    ``lags[-1]`` slots plus one block. Every method takes and returns SI units (s, m).
    """

    def __init__(self, n_axes: int, grid_s: float, max_lag_s: float, lag_count: int) -> None:
        longest = max(4, math.ceil(max_lag_s / grid_s))
        self.grid_s = grid_s
        self.n_axes = n_axes
        self.lags = np.unique(np.rint(np.geomspace(1.0, longest, lag_count)).astype(np.intp))
        self._hist = int(self.lags[-1])
        self._buf = np.full((self._hist + BLOCK_SLOTS, n_axes), np.nan)
        # buffer rows of the partners of each pending slot at each lag (BLOCK_SLOTS, L)
        self._pair_index = self._hist + np.arange(BLOCK_SLOTS)[:, None] - self.lags[None, :]
        self._pending = 0
        self.sums_m2 = np.zeros((self.lags.size, n_axes))
        self.pairs = np.zeros((self.lags.size, n_axes))
        self._t0: float | None = None
        self._slot = -1
        self.first_slot = -1
        self.present = np.zeros(n_axes, dtype=np.int64)  # finite values per column, at flush
        self._span_before_s = 0.0  # span of restored sums (s)
        self._limit: FloatArray | None = None  # squared one-slot jump limit per axis (m^2)
        self.screened = 0  # slots with at least one axis screened out as a jump
        self._jump_sum_m2 = np.zeros(n_axes)  # winsorised one-slot jump^2 sums (m^2)
        self._jump_n = np.zeros(n_axes, dtype=np.int64)
        # motion compensation: dead-reckoned displacement, last velocity and time
        # (plain floats: per fix, three-element numpy operations would cost more than the sums)
        self._offset_m = [0.0] * n_axes
        self._vel: list[float] | None = None
        self._t_vel: float | None = None
        self.vel_noise_sum = [0.0] * n_axes  # sum of r_vel * dt per axis (m^2/s)
        self.vel_noise_n = 0

    @property
    def span_s(self) -> float:
        """Time from the first to the last slot written (s), restored sums included."""
        own = 0.0 if self.first_slot < 0 else (self._slot - self.first_slot) * self.grid_s
        return self._span_before_s + own

    def add(
        self,
        t_s: float,
        position_m: FloatArray,
        velocity_mps: FloatArray | None = None,
        velocity_var: FloatArray | None = None,
    ) -> None:
        """One fix at time ``t_s``: positions (axes,), NaN where absent.

        With ``velocity_mps`` (axes,) the fix is motion-compensated by the dead-reckoned
        displacement; ``velocity_var`` (axes,) is the velocity rows' white variance.
        """
        value: FloatArray | list[float]
        if velocity_mps is not None:
            # an axis without a measured velocity (NMEA has no vertical one) is not
            # compensated: its raw fixes are used, as for an antenna that keeps its height
            # on that axis
            absent = [math.isnan(v) for v in velocity_mps.tolist()]
            if all(absent):
                self.break_continuity()  # no velocity at all: the displacement is unknown
                return
            vel = [0.0 if no else v for no, v in zip(absent, velocity_mps.tolist(), strict=True)]
            if self._t_vel is not None and t_s - self._t_vel > MAX_DEAD_RECKONING_STEP_S:
                self.break_continuity()  # too long to integrate the velocity across
            if self._vel is not None and self._t_vel is not None:
                half_dt = 0.5 * (t_s - self._t_vel)
                self._offset_m = [
                    o + half_dt * (a + b)
                    for o, a, b in zip(self._offset_m, self._vel, vel, strict=True)
                ]
                if velocity_var is not None:
                    self.vel_noise_sum = [
                        acc + (0.0 if no else w) * 2.0 * half_dt
                        for acc, no, w in zip(
                            self.vel_noise_sum, absent, velocity_var.tolist(), strict=True
                        )
                    ]
                    self.vel_noise_n += 1
            self._vel = vel
            self._t_vel = t_s
            value = [p - o for p, o in zip(position_m.tolist(), self._offset_m, strict=True)]
        else:
            value = position_m
        if self._t0 is None:
            self._t0 = t_s
        slot = round((t_s - self._t0) / self.grid_s)
        if slot <= self._slot:
            return  # this slot already holds a fix
        missing = slot - self._slot - 1 if self._slot >= 0 else 0
        if missing >= self._hist:
            self._forget_history()
        else:
            for _ in range(missing):
                self._push(None)
        self._slot = slot
        if self.first_slot < 0:
            self.first_slot = slot
        self._push(value)

    def break_continuity(self, columns: slice | None = None) -> None:
        """No pair may straddle this point: dead reckoning lost (no velocity), or the antenna
        moves while raw fixes are fitted. ``columns``: only these (the default: all, and the
        dead reckoning restarts)."""
        if columns is not None:
            self.flush()
            self._buf[:, columns] = np.nan
            return
        self._forget_history()
        self._vel = None
        self._t_vel = None

    def _forget_history(self) -> None:
        self.flush()
        self._buf[:] = np.nan

    def _push(self, value: FloatArray | list[float] | None) -> None:
        row = self._buf[self._hist + self._pending]
        if value is None:
            row[:] = np.nan
        else:
            row[:] = value
        self._pending += 1
        if self._pending == BLOCK_SLOTS:
            self.flush()

    def flush(self) -> None:
        """Add the pending slots' pairs to the sums (vectorised over slots, lags and axes)."""
        n = self._pending
        if n == 0:
            return
        h = self._hist
        new = self._buf[h : h + n]
        self.present += np.isfinite(new).sum(axis=0)
        # gross outliers: a one-slot jump beyond JUMP_SIGMAS of the lag-1 spread (a gap
        # or a screened slot before a fix leaves it unscreened: NaN compares False). The
        # spread is the mean of every one-slot jump^2, each clipped at the limit
        # (winsorised), not of the jumps let through: a limit learned on a quiet start
        # (an antenna standing still, centimetres) would otherwise screen every later
        # metre-level jump and never grow; a gross outlier adds at most one limit to it.
        prev = np.concatenate((self._buf[h - 1 : h], new[:-1]))
        jump2 = (new - prev) ** 2
        with np.errstate(invalid="ignore"):
            if self._limit is not None:
                bad = jump2 > self._limit
                if bad.any():
                    self.screened += int(bad.any(axis=1).sum())
                    new[bad] = np.nan
                jump2 = np.minimum(jump2, self._limit)
        seen = np.isfinite(jump2)
        self._jump_sum_m2 += np.where(seen, jump2, 0.0).sum(axis=0)
        self._jump_n += seen.sum(axis=0)
        idx = self._pair_index[:n]
        d = new[:, None, :] - self._buf[idx]  # (slots, lags, axes)
        absent = np.isnan(d)
        d[absent] = 0.0
        self.sums_m2 += np.einsum("ila,ila->la", d, d)
        self.pairs += n - np.count_nonzero(absent, axis=0)
        if self._jump_n.min() >= MIN_PAIRS:
            self._limit = JUMP_SIGMAS**2 * self._jump_sum_m2 / self._jump_n
        self._buf[:h] = self._buf[n : n + h]
        self._buf[h:] = np.nan
        self._pending = 0

    def variogram(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(lags_s (L,), gamma (L, axes) m^2, pairs (L, axes)); gamma NaN where no pairs.

        With motion compensation, the velocity noise's share sigma_vel^2 dt tau / 2 is
        already subtracted.
        """
        self.flush()
        lags_s = self.lags * self.grid_s
        with np.errstate(invalid="ignore", divide="ignore"):
            gamma = np.where(self.pairs > 0, 0.5 * self.sums_m2 / self.pairs, np.nan)
        if self.vel_noise_n > 0:
            density = np.asarray(self.vel_noise_sum) / self.vel_noise_n  # mean r_vel dt (m^2/s)
            gamma = gamma - 0.5 * density[None, :] * lags_s[:, None]
        return lags_s.astype(np.float64), gamma, self.pairs.copy()

    def to_state(self) -> dict[str, Any]:
        """The sums as plain JSON-able values (the history of recent slots is not kept)."""
        self.flush()
        return {
            "grid_s": self.grid_s,
            "lags": [int(k) for k in self.lags],
            "sums_m2": self.sums_m2.tolist(),
            "pairs": self.pairs.tolist(),
            "present": [int(v) for v in self.present],
            "span_s": self.span_s,
            "vel_noise_sum": list(self.vel_noise_sum),
            "vel_noise_n": self.vel_noise_n,
        }

    def restore(self, state: Mapping[str, Any]) -> None:
        """Take over sums saved by :meth:`to_state` (same grid and lags, else ModelError)."""
        try:
            same = float(state["grid_s"]) == self.grid_s and [int(k) for k in state["lags"]] == [
                int(k) for k in self.lags
            ]
            sums = np.asarray(state["sums_m2"], dtype=np.float64)
            pairs = np.asarray(state["pairs"], dtype=np.float64)
            vel_sum = np.asarray(state["vel_noise_sum"], dtype=np.float64)
            present, span, vel_n = (
                np.asarray(state["present"], dtype=np.int64),
                float(state["span_s"]),
                int(state["vel_noise_n"]),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ModelError(f"malformed lag-sum state: {exc}") from exc
        if not same or sums.shape != self.sums_m2.shape or pairs.shape != self.pairs.shape:
            raise ModelError("saved lag sums were made with another grid or lag set")
        if vel_sum.shape != (len(self.vel_noise_sum),) or present.shape != self.present.shape:
            raise ModelError("saved lag sums have another number of axes")
        self.sums_m2, self.pairs = sums, pairs
        self.vel_noise_sum, self.vel_noise_n = vel_sum.tolist(), vel_n
        self.present = present
        self._span_before_s = span


# --------------------------------------------------------------------------
# The fit and its uncertainty
# --------------------------------------------------------------------------


def _rho(tau_s: FloatArray, beta_per_s: FloatArray) -> FloatArray:
    bt = beta_per_s * tau_s
    return np.asarray(np.exp(-bt) * (1.0 + bt), dtype=np.float64)


def _wls(f: FloatArray, g: FloatArray, w: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Per row of f (B, L): (s_v2, s2, cost) of g ~ s_v2 + s2 f, weights w (L,), s_v2 >= 0."""
    a11 = w.sum()
    a12 = f @ w
    a22 = (f * f) @ w
    b1 = float(w @ g)
    b2 = f @ (w * g)
    det = a11 * a22 - a12 * a12
    with np.errstate(invalid="ignore", divide="ignore"):
        sv2 = (a22 * b1 - a12 * b2) / det
        s2 = (a11 * b2 - a12 * b1) / det
        neg = ~(sv2 >= 0.0)
        sv2 = np.where(neg, 0.0, sv2)
        s2 = np.where(neg, b2 / a22, s2)
    resid = g[None, :] - sv2[:, None] - s2[:, None] * f
    cost = (resid * resid) @ w
    cost = np.where(s2 > 0.0, cost, np.inf)
    return sv2, s2, cost


@functools.lru_cache(maxsize=4)
def _beta_grid(lo_per_s: float, hi_per_s: float) -> tuple[FloatArray, FloatArray]:
    """The search grid of beta (1/s) and its logarithm (read-only: shared between fits)."""
    betas = np.geomspace(lo_per_s, hi_per_s, BETA_GRID_POINTS)
    log_b = np.log(betas)
    betas.setflags(write=False)
    log_b.setflags(write=False)
    return betas, log_b


def fit_variogram(
    lags_s: FloatArray,
    gamma_m2: FloatArray,
    pairs: FloatArray,
    beta_guess_per_s: float,
    span_s: float,
    beta_range_per_s: tuple[float, float],
) -> tuple[float, float, float] | None:
    """Fit (beta 1/s, sigma_u m, white sigma m) to one axis's variogram, or None.

    ``lags_s``, ``gamma_m2``, ``pairs`` (L,) as from :meth:`LagSums.variogram`. Lags up to
    FIT_BETA_TAU / beta (the guess, then the first pass's result) and FIT_SPAN_FRACTION of
    ``span_s`` enter; None when fewer than 4 usable lags or no positive sigma_u^2.
    """
    betas, log_b = _beta_grid(*beta_range_per_s)
    usable = np.isfinite(gamma_m2) & (pairs >= MIN_PAIRS)
    beta = beta_guess_per_s
    weights_from: tuple[float, float, float] | None = None
    result: tuple[float, float, float] | None = None
    for _ in range(2):
        tau_max = min(FIT_BETA_TAU / beta, FIT_SPAN_FRACTION * span_s)
        sel = usable & (lags_s <= tau_max)
        if int(sel.sum()) < 4:
            sel = usable & (lags_s <= FIT_SPAN_FRACTION * span_s)
            if int(sel.sum()) < 4:
                return result
        tau, g = lags_s[sel], gamma_m2[sel]
        if weights_from is None:
            model = np.maximum(g, 1e-12)
        else:
            b0, s20, sv20 = weights_from
            model = sv20 + s20 * (1.0 - _rho(tau, np.asarray(b0)))
        w = 1.0 / np.maximum(model, 1e-12) ** 2
        f = 1.0 - _rho(tau[None, :], betas[:, None])
        _, _, cost = _wls(f, g, w)
        i = int(np.argmin(cost))
        if not math.isfinite(float(cost[i])):
            return result
        lb = float(log_b[i])
        if 0 < i < betas.size - 1 and all(math.isfinite(float(cost[j])) for j in (i - 1, i + 1)):
            c0, c1, c2 = float(cost[i - 1]), float(cost[i]), float(cost[i + 1])
            curv = c0 - 2.0 * c1 + c2
            if curv > 0.0:
                lb += 0.5 * (c0 - c2) / curv * float(log_b[1] - log_b[0])
        beta = math.exp(lb)
        sv2, s2, cost1 = _wls(f=1.0 - _rho(tau[None, :], np.array([[beta]])), g=g, w=w)
        if not (math.isfinite(float(cost1[0])) and float(s2[0]) > 0.0):
            return result
        weights_from = (beta, float(s2[0]), float(sv2[0]))
        result = (beta, math.sqrt(float(s2[0])), math.sqrt(float(sv2[0])))
    return result


def whittle_log_se(
    beta_per_s: float, sigma_u_m: float, white_sigma_m: float, grid_s: float, span_s: float
) -> tuple[float, float]:
    """Cramer-Rao standard errors of (ln beta, ln sigma_u) from ``span_s`` of data at ``grid_s``.

    Whittle's Fisher information F = T / (2 pi) int_0^(pi/dt) d ln S d ln S^T dw for
    S(w) = 4 beta^3 sigma_u^2 / (w^2 + beta^2)^2 + s_v^2 dt, parameters (ln beta,
    ln sigma_u, ln s_v). ``inf`` when there is no data.
    """
    if span_s <= 0.0:
        return math.inf, math.inf
    w = np.geomspace(1e-3 * beta_per_s, math.pi / grid_s, 600)
    den = w * w + beta_per_s**2
    su = 4.0 * beta_per_s**3 * sigma_u_m**2 / den**2
    sv = max(white_sigma_m, 1e-6) ** 2 * grid_s
    s = su + sv
    d = np.stack(
        [su * (3.0 - 4.0 * beta_per_s**2 / den) / s, 2.0 * su / s, np.full_like(w, 2.0) * sv / s]
    )
    integrand = d[:, None, :] * d[None, :, :]
    fisher = span_s / (2.0 * math.pi) * np.trapezoid(integrand, w, axis=2)
    try:
        cov = np.linalg.inv(fisher)
    except np.linalg.LinAlgError:
        return math.inf, math.inf
    return math.sqrt(max(float(cov[0, 0]), 0.0)), math.sqrt(max(float(cov[1, 1]), 0.0))


# --------------------------------------------------------------------------
# Refit decisions and the swap (shared by AdaptiveFilter and the batched study)
# --------------------------------------------------------------------------


def refit_axes(
    lags_s: FloatArray,
    gamma_m2: FloatArray,
    pairs: FloatArray,
    span_s: float,
    current: Sequence[ErrorModel],
    previous: Sequence[AxisEstimate],
    config: AdaptiveConfig,
) -> tuple[tuple[AxisEstimate, ...], tuple[ErrorModel, ...], tuple[int, ...], bool]:
    """Fit each axis's variogram (columns of ``gamma_m2`` (L, axes)) and apply the bounds
    and the hysteresis. Returns (estimates, models to use, changed axes, any fit succeeded);
    an axis whose fit fails keeps its previous estimate and model."""
    c = config
    estimates = list(previous)
    errors = list(current)
    changed: list[int] = []
    fitted = False
    for a, model in enumerate(current):
        fit = fit_variogram(
            lags_s, gamma_m2[:, a], pairs[:, a], model.beta_per_s, span_s, c.beta_range_per_s
        )
        if fit is None:
            continue
        fitted = True
        beta = min(max(fit[0], c.beta_range_per_s[0]), c.beta_range_per_s[1])
        sigma = min(max(fit[1], c.sigma_u_range_m[0]), c.sigma_u_range_m[1])
        se_b, se_s = whittle_log_se(beta, sigma, fit[2], c.grid_s, span_s)
        estimates[a] = AxisEstimate(beta, sigma, fit[2], se_b, se_s)
        moved = abs(math.log(beta / model.beta_per_s))
        moved = max(moved, abs(math.log(sigma / model.sigma_u_m)) if model.sigma_u_m > 0 else 1e9)
        if moved > math.log1p(c.hysteresis):
            errors[a] = ErrorModel(beta, sigma)
            changed.append(a)
    return tuple(estimates), tuple(errors), tuple(changed), fitted


def widen_for_swap(
    P_axis: FloatArray,
    old: AxisDesign,
    new: AxisDesign,
    velocity: VelocityModel,
    dt_s: float,
    r_axis: FloatArray,
    epochs: int,
) -> FloatArray:
    """One augmented axis's P (4x4) for a swap from ``old`` to ``new`` with the state kept.

    Variance goes in only along d = e_x - e_u (the sum x + u, which the fixes measure, keeps
    its variance): P + c d d^T with c = P_xx (v_new / v_old - 1), v the position variance of
    each model's regular run at ``epochs`` (:func:`~markovgps.core.riccati.riccati_position_var`).
    c < 0 (a model that trusts itself more) is not applied: the kept estimate was made with the
    old, wrong gains, so it is not better than the old P says; the new model's P recursion
    shrinks P.
    """
    r = np.asarray(r_axis, dtype=np.float64)
    v_old = riccati_position_var(old, velocity, dt_s, r, epochs)
    v_new = riccati_position_var(new, velocity, dt_s, r, epochs)
    c = float(P_axis[0, 0]) * (v_new / v_old - 1.0)
    out = np.array(P_axis, dtype=np.float64)
    if c > 0.0:
        d = np.array([1.0, 0.0, -1.0, 0.0])
        out += c * np.outer(d, d)
    return out


# --------------------------------------------------------------------------
# The adaptive filter
# --------------------------------------------------------------------------


class AdaptiveFilter:
    """A KalmanBank whose error models (beta, sigma_u per axis) are learned while it runs.

    ``prior`` is an augmented BankDesign: its vehicle and velocity models stay, its error
    models are the starting guess. The bank's options (gate, outage limit, steady
    tolerance) pass through. :meth:`step` is the bank's step plus the estimator; the live
    bank is :attr:`bank` (a new object after each swap: always reach it through here).
    """

    def __init__(
        self,
        prior: BankDesign,
        config: AdaptiveConfig | None = None,
        *,
        gate_probability: float | None = None,
        outage_limit_s: float = math.inf,
        steady_rtol: float = 1e-10,
    ) -> None:
        if not prior.augmented:
            raise ModelError("an adaptive filter needs an augmented design (error models)")
        self.config = config if config is not None else AdaptiveConfig()
        self._bank_options: dict[str, Any] = {
            "gate_probability": gate_probability,
            "outage_limit_s": outage_limit_s,
            "steady_rtol": steady_rtol,
        }
        self.bank = KalmanBank(prior, **self._bank_options)
        compensate = self.config.compensate_motion
        self.compensating = (
            prior.velocity is VelocityModel.DOPPLER if compensate is None else compensate
        )
        c = self.config
        self.lag_sums = LagSums(prior.n_axes, c.grid_s, c.max_lag_s, c.lag_count)
        self.t_s = 0.0
        self._next_fit_s = c.first_fit_s
        self._since_start = 0
        self._dt_s = c.grid_s
        self._last_r: FloatArray | None = None
        self.fits = 0
        self.swaps = 0
        self.frozen = False  # the estimator pauses: the antenna moves (raw-fix fitting only)
        self.frozen_epochs = 0
        self._velocity_index = prior.position_index + 1
        self._log: list[tuple[float, FloatArray, FloatArray]] | None = []
        self._estimates = tuple(
            AxisEstimate(e.beta_per_s, e.sigma_u_m, math.nan, math.inf, math.inf)
            for e in self.errors
        )

    # -- read-outs ------------------------------------------------------------
    @property
    def errors(self) -> tuple[ErrorModel, ...]:
        """The error models the filter uses now, per axis."""
        out = []
        for axis in self.bank.design.axes:
            assert axis.error is not None
            out.append(axis.error)
        return tuple(out)

    @property
    def learned(self) -> LearnedModel:
        """A frozen snapshot of the estimates, their uncertainties and the models in use."""
        return LearnedModel(
            self._estimates, self.errors, self.lag_sums.span_s, self.fits, self.swaps, self.frozen
        )

    # -- the step ---------------------------------------------------------------
    def step(self, dt_s: float, z: FloatArray, r: FloatArray) -> StepReport:
        """The bank's step (see :meth:`KalmanBank.step`), then the estimator's share.

        Every fix enters the lag sums, the ones the gate rejected too: a wrong model's gate
        must not starve its own correction. Gross outliers are screened by the lag sums'
        own jump test instead (:data:`JUMP_SIGMAS`).
        """
        first = not self.bank.started
        report = self.bank.step(dt_s, z, r)
        if not first:
            self.t_s += dt_s
            # the nominal epoch interval (a slow average, so that a gap does not count)
            self._dt_s += 0.01 * (min(dt_s, 2.0 * self._dt_s) - self._dt_s)
        self._since_start = 1 if report.reinitialised else self._since_start + 1
        if self._log is not None:
            if report.reinitialised or self.t_s > self.config.replay_s:
                self._log = None
            else:
                self._log.append((dt_s, z.copy(), r.copy()))
        self._last_r = r
        if self.compensating:
            self.lag_sums.add(self.t_s, z[0::2], z[1::2], r[1::2])
        else:
            v = self.bank.x[self._velocity_index]
            if float(np.dot(v, v)) > self.config.freeze_speed_mps**2:
                if not self.frozen:
                    self.lag_sums.break_continuity()
                    self.frozen = True
                self.frozen_epochs += 1
            else:
                self.frozen = False
                self.lag_sums.add(self.t_s, z[0::2])
        if self.t_s >= self._next_fit_s:
            # intervals double from the first fit up to refit_every_s
            self._next_fit_s = self.t_s + min(self.config.refit_every_s, self.t_s)
            self.refit()
        return report

    def refit(self) -> bool:
        """Fit every axis now and swap the models that moved beyond the hysteresis.

        Returns True when the filter's model changed.
        """
        lags_s, gamma, pairs = self.lag_sums.variogram()
        span = float(self.lag_sums.present.max()) * self.config.grid_s
        estimates, errors, changed, fitted = refit_axes(
            lags_s, gamma, pairs, span, self.errors, self._estimates, self.config
        )
        self.fits += int(fitted)
        self._estimates = estimates
        if changed:
            self.swap_errors(errors)
            return True
        return False

    def swap_errors(self, errors: Sequence[ErrorModel]) -> None:
        """Give the filter new error models (see the module docstring): within ``replay_s``
        of the start the logged epochs are re-filtered; later x and P are kept, P widened
        along x - u of each changed axis."""
        old = self.bank
        design = old.design
        if len(errors) != design.n_axes:
            raise ModelError(f"need {design.n_axes} error models, got {len(errors)}")
        new_design = BankDesign(
            tuple(AxisDesign(ax.vehicle, e) for ax, e in zip(design.axes, errors, strict=True)),
            design.velocity,
        )
        bank = KalmanBank(new_design, **self._bank_options)
        if self._log is not None:
            for dt_s, z, r_k in self._log:  # re-filter the first minutes with the new model
                bank.step(dt_s, z, r_k)
        else:
            P = np.array(old.P, dtype=np.float64)
            r = self._last_r if self._last_r is not None else np.ones(design.n_meas)
            for a, (ax_old, ax_new) in enumerate(zip(design.axes, new_design.axes, strict=True)):
                if ax_old.error == ax_new.error or not old.started:
                    continue
                s = design.axis_slice(a)
                P[s, s] = widen_for_swap(
                    P[s, s],
                    ax_old,
                    ax_new,
                    design.velocity,
                    self._dt_s,
                    r[2 * a : 2 * a + 2],
                    max(self._since_start, 1),
                )
            bank.x, bank.P = np.array(old.x, dtype=np.float64), P
            bank.started = old.started
        bank.epochs, bank.rejected = old.epochs, old.rejected
        bank.reinitialisations = old.reinitialisations
        self.bank = bank
        self.swaps += 1

    # -- state management -----------------------------------------------------
    def reset(self, position_m: FloatArray | None = None) -> None:
        """Restart the filter from its prior (the learned models and lag sums stay)."""
        self.bank.reset(position_m)
        self._since_start = 0
        self._log = None

    def reset_error_state(self) -> None:
        """See :meth:`KalmanBank.reset_error_state` (the learned models and sums stay; a
        different error process calls for :meth:`restart_learning` too)."""
        self.bank.reset_error_state()
        self._log = None

    def restart_learning(self) -> None:
        """Forget the lag sums and estimates (keep the models in use as the new prior), e.g.
        after a change of fix type whose error is a different process."""
        c = self.config
        self.lag_sums = LagSums(self.bank.design.n_axes, c.grid_s, c.max_lag_s, c.lag_count)
        self._next_fit_s = self.t_s + c.first_fit_s
        self._estimates = tuple(
            AxisEstimate(e.beta_per_s, e.sigma_u_m, math.nan, math.inf, math.inf)
            for e in self.errors
        )

    def to_state(self) -> dict[str, Any]:
        """The learned models, estimates, counters and lag sums as JSON-able plain values."""
        return {
            "version": _STATE_VERSION,
            "in_use": [{"beta_per_s": e.beta_per_s, "sigma_u_m": e.sigma_u_m} for e in self.errors],
            "estimates": [
                {
                    "beta_per_s": e.beta_per_s,
                    "sigma_u_m": e.sigma_u_m,
                    "white_sigma_m": e.white_sigma_m,
                    "beta_log_se": e.beta_log_se,
                    "sigma_u_log_se": e.sigma_u_log_se,
                }
                for e in self._estimates
            ],
            "fits": self.fits,
            "swaps": self.swaps,
            "lag_sums": self.lag_sums.to_state(),
        }

    @classmethod
    def from_state(
        cls,
        prior: BankDesign,
        state: Mapping[str, Any],
        config: AdaptiveConfig | None = None,
        **bank_options: Any,
    ) -> AdaptiveFilter:
        """An adaptive filter that starts from a saved :meth:`to_state` (the saved models in
        use replace ``prior``'s error models; the lag sums continue). The Kalman state itself
        is the caller's to persist (``bank.x``, ``bank.P``). Raises ModelError on a malformed
        or foreign state."""
        try:
            if int(state["version"]) != _STATE_VERSION:
                raise ModelError(f"unknown adaptive state version {state['version']!r}")
            in_use = [
                ErrorModel(float(e["beta_per_s"]), float(e["sigma_u_m"])) for e in state["in_use"]
            ]
            estimates = [
                AxisEstimate(
                    float(e["beta_per_s"]),
                    float(e["sigma_u_m"]),
                    float(e["white_sigma_m"]),
                    float(e["beta_log_se"]),
                    float(e["sigma_u_log_se"]),
                )
                for e in state["estimates"]
            ]
            fits, swaps = int(state["fits"]), int(state["swaps"])
            lag_state = state["lag_sums"]
        except (KeyError, TypeError, ValueError) as exc:
            raise ModelError(f"malformed adaptive state: {exc}") from exc
        if len(in_use) != prior.n_axes or len(estimates) != prior.n_axes:
            raise ModelError("saved adaptive state has another number of axes")
        design = BankDesign(
            tuple(replace(ax, error=e) for ax, e in zip(prior.axes, in_use, strict=True)),
            prior.velocity,
        )
        out = cls(design, config, **bank_options)
        out.lag_sums.restore(lag_state)
        out._estimates = tuple(estimates)
        out.fits, out.swaps = fits, swaps
        if out.lag_sums.span_s >= out.config.first_fit_s:
            out._next_fit_s = out.config.refit_every_s
        return out
