"""What the filter gives for one epoch, apart from any wire format.

* :class:`SmoothedFix`: the fix to publish (the filter's position and velocity in the
  receiver's epoch, velocity as east/north/up *and* as speed, track and climb), the
  receiver's own fix, the filter's uncertainty and its report.
* :class:`FixUncertainty`: the filter's 1-sigma position uncertainty in east/north/up.
* :class:`FilterReport`: the filter's state for the MARKOVGPS extension object.
* :class:`FilterStep`: one Kalman step as the filter fed it to its engine (for the
  fixed-interval smoother of ``replay --smooth``).

The gpsd JSON and NMEA encoders (:mod:`markovgps.daemon.service`) only format these.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from markovgps.core.confidence import principal_variances_en
from markovgps.core.frames import LocalFrame
from markovgps.core.tracker import TrackerForward
from markovgps.drivers.epoch import Epoch

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, slots=True, kw_only=True)
class FixUncertainty:
    """The filter's 1-sigma position uncertainty (m) in local east/north/up.

    ``cov_en_m2`` is the east-north covariance (m^2); up is treated as uncorrelated.
    ``sigma_u_m`` is None for a 2-D fix. ``sigma_vel_enu_mps`` (when the filter estimates
    velocity) is the 1-sigma of its east, north and up velocity (m/s), ``cov_vel_en_m2ps2``
    the east-north velocity covariance.
    """

    sigma_e_m: float
    sigma_n_m: float
    sigma_u_m: float | None = None
    cov_en_m2: float = 0.0
    sigma_vel_enu_mps: tuple[float, float, float | None] | None = None
    cov_vel_en_m2ps2: float = 0.0

    def horizontal_principal_variances_m2(self) -> tuple[float, float]:
        """(major, minor) eigenvalues of the east/north covariance, m^2."""
        return principal_variances_en(self.sigma_e_m**2, self.sigma_n_m**2, self.cov_en_m2)


@dataclass(frozen=True, slots=True, kw_only=True)
class FilterReport:
    """What the filter knows about one epoch beyond the smoothed fix (m, per east/north/up)."""

    error_enu_m: tuple[float, float, float] | None = None  # estimated correlated receiver error
    sigma_enu_m: tuple[float, float, float] | None = None  # 1-sigma of the filtered position
    innovation_enu_m: tuple[float, float, float] | None = None
    nis: float | None = None
    gated: bool | None = None
    gated_epochs: int | None = None
    epochs: int | None = None
    #: the robust tracker's counters since start (core/tracker.py; None for the Kalman bank):
    #: measurement rows down-weighted / rejected, model breaks that reset the error state /
    #: re-initialised the position, epochs held for an unconfirmed time tag, epochs withheld
    #: because one fix no other confirmed carried the estimate, zero-velocity steps,
    #: epochs whose velocity was set aside as the fix's own difference
    downweighted_rows: int | None = None
    rejected_rows: int | None = None
    error_resets: int | None = None
    reinits: int | None = None
    time_rejects: int | None = None
    unconfirmed: int | None = None
    still_epochs: int | None = None
    velocity_set_aside: int | None = None


@dataclass(frozen=True, slots=True)
class SmoothedFix:
    """One epoch after the filter.

    ``epoch`` is the fix to publish: the filter's position and velocity (``vel_enu_mps`` and
    ``speed_mps``/``track_deg``/``climb_mps``) in the receiver's epoch when ``filtered``, else
    the receiver's own; ``raw`` the receiver's epoch; ``uncertainty`` the filter's 1-sigma
    (None when not filtered); ``report`` the extension members (None when not filtered).
    """

    epoch: Epoch
    raw: Epoch
    filtered: bool
    uncertainty: FixUncertainty | None
    report: FilterReport | None

    @classmethod
    def unfiltered(cls, epoch: Epoch) -> SmoothedFix:
        """The receiver's epoch passed on as it is."""
        return cls(epoch, epoch, False, None, None)


@dataclass(frozen=True, slots=True, eq=False)
class FilterStep:
    """One step of the filter's bank: ``dt_s`` (s), ``z`` (6,) and ``r`` (6,) in the bank's
    row order (east pos, vel, north pos, vel, up pos, vel; NaN = absent; m, m/s, m^2,
    m^2/s^2), in the local ``frame``. ``accepted`` is False when the gate rejected it;
    ``restart`` True when the filter started afresh or reset its error state here."""

    dt_s: float
    z: FloatArray
    r: FloatArray
    accepted: bool
    restart: bool
    frame: LocalFrame | None
    #: the robust tracker's forward pass at this step, per axis block (core/tracker.py),
    #: for its RTS
    forward: TrackerForward | None = None
