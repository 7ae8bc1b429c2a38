"""The measurement noise R of each epoch, and how a receiver's GST figures enter it.

R models the *white* part V of the measurement error (MODEL.md section 5):
the correlated part u is in the state. A receiver's own error estimates (NMEA
GST, GSOF 12, TSIP sigmas) estimate its *total* error, u included, so they
cannot be R. What they do carry is how the error level changes from epoch to
epoch (geometry, satellites lost, multipath): the policy here uses them only
as a *relative* scale of the configured white variances:

    r_pos(axis) = sigma_p(axis)^2 * clip((gst(axis) / gst_ref(axis))^2, lo, hi)

with ``gst_ref`` a slow running reference of the receiver's own figures (the
exponential average of log GST over ``reference_time_s``, about ten minutes), the ratio
rounded to quarter octaves (steps of 19 %, with hysteresis) so that a steady receiver gives
the same R every epoch and the filter's steady-state path applies.
A receiver whose GST is steady gets the configured R; a GST spike to three
times its usual level makes that epoch's position count 1/9 as much. The
clip bounds keep one absurd figure from disabling or dominating the filter.
Velocity variances are not scaled (GST says nothing about Doppler).

That relative policy is the model-matched bank's. The robust tracker (:mod:`.tracker`),
whose configured error state may be far smaller than a real receiver's error, also takes
the stated figures as a *floor* of the row's total error, :func:`stated_position_variances`:
r_pos(axis) = max(r_pos(axis), sigma_stated(axis)^2 - var_u(axis)).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .errors import ModelError

#: A new R level only when the GST ratio is this many quarter octaves from the current one.
_HYSTERESIS_QUARTERS = 1.0

FloatArray = NDArray[np.float64]

#: The stated sigma sets the white row only beyond this factor over the model's total.
_STATED_FACTOR = 2.0


@dataclass
class GstScaler:
    """Turns nominal white variances and a receiver's GST sigmas into one epoch's R.

    ``sigma_p_m`` (axes,) and ``sigma_v_mps`` (axes,) are the configured white
    sigmas; :meth:`variances` returns the row variances (2 * axes,) in the
    bank's order [pos, vel] per axis.
    """

    sigma_p_m: tuple[float, ...]
    sigma_v_mps: tuple[float, ...]
    reference_time_s: float = 600.0
    lo: float = 0.25
    hi: float = 16.0
    _log_ref: list[float] | None = field(default=None, init=False, repr=False)
    _level: list[int] = field(default_factory=list, init=False, repr=False)
    _count: list[int] = field(default_factory=list, init=False, repr=False)

    def __post_init__(self) -> None:
        if len(self.sigma_p_m) != len(self.sigma_v_mps):
            raise ModelError("sigma_p_m and sigma_v_mps need one value per axis")
        if not 0.0 < self.lo <= 1.0 <= self.hi:
            raise ModelError(f"need 0 < lo <= 1 <= hi, got lo={self.lo}, hi={self.hi}")
        self._nominal = np.empty(2 * len(self.sigma_p_m))
        self._nominal[0::2] = np.square(self.sigma_p_m)
        self._nominal[1::2] = np.square(self.sigma_v_mps)

    @property
    def nominal(self) -> FloatArray:
        """The configured white variances (2 * axes,), without any GST scaling."""
        return self._nominal.copy()

    def variances(self, gst_sigma_m: tuple[float | None, ...] | None, dt_s: float) -> FloatArray:
        """This epoch's R diagonal; ``gst_sigma_m`` (axes,) or None when the receiver sent none."""
        r = self._nominal.copy()
        if gst_sigma_m is None:
            return r
        if self._log_ref is None:
            self._log_ref = [math.nan] * len(self.sigma_p_m)
            self._level = [0] * len(self.sigma_p_m)
            self._count = [1] * len(self.sigma_p_m)
        w_slow = min(1.0, max(dt_s, 0.0) / self.reference_time_s)
        for a, s in enumerate(gst_sigma_m):
            if s is None or not s > 0.0 or not math.isfinite(s):
                continue
            ls = math.log(s)
            ref = self._log_ref[a]
            if math.isnan(ref):
                self._log_ref[a] = ls
                continue  # the first figure defines the reference: scale 1
            # in quarter octaves, with hysteresis: while the receiver's level holds, R
            # repeats exactly, so the filter's steady-state step (and its cache) can serve
            quarters = 8.0 * (ls - ref) / math.log(2.0)
            if abs(quarters - self._level[a]) > _HYSTERESIS_QUARTERS:
                self._level[a] = round(quarters)
            r[2 * a] *= min(self.hi, max(self.lo, 2.0 ** (self._level[a] / 4.0)))
            # a running mean over the first figures, the slow average after them
            self._count[a] += 1
            w = max(w_slow, 1.0 / self._count[a])
            self._log_ref[a] = ref + w * (ls - ref)
        return r


def stated_position_variances(
    r: FloatArray,
    stated_sigma_m: tuple[float | None, ...] | None,
    error_var_m2: tuple[float, ...],
) -> FloatArray:
    """The white position variances of a filter whose error state is configured, when the
    receiver states its own (total) position sigmas.

    ``r`` (2 * axes,) is the epoch's R diagonal in the [pos, vel] order of
    :meth:`GstScaler.variances`; ``stated_sigma_m`` (axes,) the receiver's own 1-sigma per
    axis (m; None or a non-positive figure where it states nothing); ``error_var_m2``
    (axes,) the stationary variance of the correlated error the filter's state carries on
    each axis (m^2, :attr:`markovgps.core.tracker.ErrorComponents.variance_m2`).

    The rule: a receiver's stated sigma estimates its *total* position error, correlated
    part included. The filter's position row carries the error state u (variance
    ``error_var_m2``) plus the white row noise r_p, so the total it assumes is
    ``var_u + r_p``. Where the receiver states more, the white row takes the rest:

        r_p(axis) = max(r_p(axis), sigma_stated(axis)^2 - var_u(axis))

    so that ``var_u + r_p = sigma_stated^2``: the filter's measurement model does not claim
    a much smaller error than the receiver itself states (a single-point fix in urban
    multipath states 4-30 m; the configured model 1.5 m). It applies only where the stated
    sigma exceeds the model's total sqrt(var_u + r_p) by more than ``_STATED_FACTOR`` (2):
    within that factor the configured model explains the receiver (its correlated part in
    the state, where it belongs; the simulator's honest GST is such a case, and moving its
    white share into r_p made the city drives worse), and a stated figure is itself
    uncertain by tens of percent. A receiver that states nothing, an RTK receiver or one
    the model explains keeps today's R; velocity rows are unchanged. Returns a new array.
    """
    out = np.array(r, dtype=np.float64)
    if stated_sigma_m is None:
        return out
    for a, s in enumerate(stated_sigma_m):
        if s is None or not s > 0.0 or not math.isfinite(s):
            continue
        if s * s > _STATED_FACTOR**2 * (error_var_m2[a] + out[2 * a]):
            out[2 * a] = s * s - error_var_m2[a]
    return out
