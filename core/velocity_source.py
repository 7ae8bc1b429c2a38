"""Whether a receiver's velocity is a Doppler velocity or its own fix's difference.

The robust tracker (:mod:`.tracker`) takes the receiver's velocity as a Doppler velocity:
a measurement of the antenna's motion whose error is unrelated to the position error. Some
receivers report instead the backward difference of their own fixes (a Trimble Copernicus
II: at a standing antenna its 1 s fix displacement and its velocity correlate 0.97 east,
0.92 north). Such a velocity carries the position error's own changes, not the antenna's
motion; taken as a Doppler velocity, each of its changes moves the estimate as if the
antenna had moved, and the changes it leaves out (a receiver that reports zero below a
speed threshold) are held as error: the estimate walks away from the fixes and serves worse
than they do. This module tells the two apart from the data, so that the daemon can set
such a velocity aside (the tracker then runs on the fixes alone, as for a receiver that
gives none).

**The test.** Over intervals of at most ``max_dt_s`` whose two ends both report a
horizontal speed below ``slow_mps`` (standing or creeping: the antenna's motion does not
dominate the fix displacement ``d_k = p_k - p_{k-1}``, m), per horizontal axis, the share of
the displacement's energy that the velocity explains is measured two ways:

    R_end = 1 - sum (d_k - v_k dt_k)^2 / sum d_k^2                 (velocity at the end)
    R_mid = 1 - sum (d_k - (v_{k-1} + v_k) / 2 dt_k)^2 / sum d_k^2   (mean over the interval)

(both axes pooled, each sum an exponential average over ``window`` intervals). A Doppler
velocity is instantaneous and independent of the fix error: at a standing antenna the
displacement is the fix's error and both shares are about 0; creeping with precise fixes
the mean over the interval explains it best (R_mid > R_end: a u-blox F9K in RTK, 0.78 against
0.41-0.49). A velocity that *is* the backward difference gives R_end = 1 (0.5 for the
Copernicus, whose velocity is zero 61 % of the time) and R_mid about 0.25-0.5 lower. The
velocity is taken as derived when R_end >= ``min_share`` and R_end - R_mid >= ``margin``
over at least ``min_intervals`` intervals, and as Doppler again when R_end - R_mid falls
below ``margin / 2`` (hysteresis).

An interval whose displacement exceeds ``max_step_m`` is left out: at the speeds tested it
is a position outlier or a move of the local frame, not the velocity's business; so is one
whose displacements are below a centimetre on both axes (nothing to explain).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass
class DerivedVelocityTest:
    """The test of the module docstring, fed one epoch at a time (see :meth:`update`).

    Units: times s, positions m (a local east/north frame), velocities m/s.
    """

    slow_mps: float = 0.5
    max_dt_s: float = 2.0
    max_step_m: float = 5.0
    window: float = 600.0
    min_intervals: int = 60
    min_share: float = 0.3
    margin: float = 0.2
    #: True while the velocity is taken as the fix's backward difference
    derived: bool = False
    #: epochs at which :meth:`update` answered True
    derived_epochs: int = 0
    _last: tuple[float, float, float, float, float] | None = field(default=None, repr=False)
    _sum_dd: float = field(default=0.0, repr=False)
    _sum_end: float = field(default=0.0, repr=False)
    _sum_mid: float = field(default=0.0, repr=False)
    _count: int = field(default=0, repr=False)

    @property
    def shares(self) -> tuple[float, float] | None:
        """(R_end, R_mid) so far; None before any interval counted."""
        if self._sum_dd <= 0.0:
            return None
        return 1.0 - self._sum_end / self._sum_dd, 1.0 - self._sum_mid / self._sum_dd

    def update(self, time_s: float, east_m: float, north_m: float, ve_mps: float,
               vn_mps: float) -> bool:  # fmt: skip
        """Take one epoch's fix and velocity (NaN velocity: none given) and return whether
        its velocity is to be taken as derived from the fixes."""
        here = (time_s, east_m, north_m, ve_mps, vn_mps)
        last, self._last = self._last, here
        if not all(math.isfinite(v) for v in here):
            self._last = None
            return self._answer()
        if last is not None:
            self._count_interval(last, here)
        return self._answer()

    def interrupt(self) -> None:
        """The next epoch does not continue from the last one (a restart, a new frame)."""
        self._last = None

    def _answer(self) -> bool:
        self.derived_epochs += self.derived
        return self.derived

    def _count_interval(
        self,
        last: tuple[float, float, float, float, float],
        here: tuple[float, float, float, float, float],
    ) -> None:
        t0, e0, n0, ve0, vn0 = last
        t1, e1, n1, ve1, vn1 = here
        dt = t1 - t0
        if not 0.0 < dt <= self.max_dt_s:
            return
        if math.hypot(ve0, vn0) >= self.slow_mps or math.hypot(ve1, vn1) >= self.slow_mps:
            return
        de, dn = e1 - e0, n1 - n0
        dd = de * de + dn * dn
        if dd > self.max_step_m**2 or dd < 1.0e-4:
            return
        end = (de - ve1 * dt) ** 2 + (dn - vn1 * dt) ** 2
        mid = (de - 0.5 * (ve0 + ve1) * dt) ** 2 + (dn - 0.5 * (vn0 + vn1) * dt) ** 2
        keep = 1.0 - 1.0 / self.window
        self._sum_dd = keep * self._sum_dd + dd
        self._sum_end = keep * self._sum_end + end
        self._sum_mid = keep * self._sum_mid + mid
        self._count += 1
        shares = self.shares
        if self._count < self.min_intervals or shares is None:
            return
        r_end, r_mid = shares
        if self.derived:
            self.derived = r_end - r_mid >= 0.5 * self.margin
        else:
            self.derived = r_end >= self.min_share and r_end - r_mid >= self.margin
