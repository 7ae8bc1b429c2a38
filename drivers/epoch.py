"""The epoch: one receiver fix per receiver time tag, as the drivers deliver it.

Every driver (NMEA, TSIP, Trimble Data Collector/GSOF, gpsd upstream, sim) turns
receiver bytes into :class:`Epoch` values. An epoch is immutable; a field the
receiver did not report is ``None`` (never a made-up number).

Units are in the names: degrees, metres, metres per second, seconds.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

#: Below this speed (m/s) a speed without a track is taken as standing still: it is zero
#: within the resolution of NMEA RMC speeds (0.1 knot, 0.051 m/s).
STILL_SPEED_MPS = 0.05


def track_deg(east_mps: float, north_mps: float) -> float:
    """Course over ground, degrees clockwise from true north in [0, 360), of a velocity."""
    return math.degrees(math.atan2(east_mps, north_mps)) % 360.0


class FixMode(enum.IntEnum):
    """Fix dimension, numbered as gpsd's TPV ``mode``."""

    UNKNOWN = 0
    NO_FIX = 1
    FIX_2D = 2
    FIX_3D = 3


class FixStatus(enum.IntEnum):
    """How the fix was obtained, numbered as gpsd's TPV ``status``."""

    UNKNOWN = 0
    AUTONOMOUS = 1  # gpsd "GPS"
    DGPS = 2
    RTK_FIXED = 3
    RTK_FLOAT = 4
    DEAD_RECKONING = 5
    GNSS_DR = 6
    TIME_ONLY = 7  # surveyed-in / time only
    SIMULATED = 8
    PPS_FIX = 9  # P(Y)


@dataclass(frozen=True, slots=True)
class Dops:
    """Dilutions of precision the receiver reported (dimensionless)."""

    hdop: float | None = None
    vdop: float | None = None
    pdop: float | None = None
    tdop: float | None = None
    gdop: float | None = None


@dataclass(frozen=True, slots=True)
class ReceiverSigmas:
    """The receiver's own 1-sigma error estimates (NMEA GST, GSOF 12, TSIP).

    These estimate the receiver's *total* error, slowly varying part included;
    the filter uses them only to scale its white-noise R (see core/measurement.py).
    """

    rms_m: float | None = None  # RMS of the pseudorange residuals (GST field 2)
    major_m: float | None = None  # semi-major axis of the error ellipse
    minor_m: float | None = None
    orient_deg: float | None = None  # orientation of the semi-major axis, from true north
    lat_m: float | None = None  # 1-sigma north
    lon_m: float | None = None  # 1-sigma east
    alt_m: float | None = None  # 1-sigma up


@dataclass(frozen=True, slots=True)
class Discards:
    """Cumulative counters of what the driver threw away on the way to this epoch."""

    bytes_discarded: int = 0  # bytes that belonged to no valid frame
    bad_checksums: int = 0  # frames with a wrong checksum
    unparsed: int = 0  # well-framed packets/sentences that could not be decoded


@dataclass(frozen=True, slots=True)
class Epoch:
    """One fix for one receiver time tag.

    ``time_s`` is POSIX time (UTC seconds since 1970, leap seconds excluded), with
    the date resolved; ``None`` only when the receiver never said which day it is.
    ``vel_enu_mps`` is (east, north, up) when the receiver reports velocity as a
    vector; ``speed_mps``/``track_deg``/``climb_mps`` are what it reported as
    ground speed, course over ground (true) and vertical speed.

    ``position_cov_enu_m2`` is the 3x3 covariance (m^2) of the position in local east,
    north, up, nested row by row (``cov[0][1]`` is east-north), when the position was
    computed here from the measurements (single-point positioning: the weighted least
    squares' covariance); ``None`` for a receiver's own fix. The filter may take its R
    from it. Fields are appended at the end: ``daemon/fix_filter.py`` builds epochs
    positionally.
    """

    device: str
    time_s: float | None
    mode: FixMode
    status: FixStatus = FixStatus.UNKNOWN
    lat_deg: float | None = None
    lon_deg: float | None = None
    alt_hae_m: float | None = None  # height above the WGS84 ellipsoid
    alt_msl_m: float | None = None  # height above mean sea level
    geoid_sep_m: float | None = None  # geoid separation as the receiver reported it
    speed_mps: float | None = None
    track_deg: float | None = None
    climb_mps: float | None = None
    vel_enu_mps: tuple[float, float, float] | None = None
    satellites_used: int | None = None
    dops: Dops | None = None
    sigmas: ReceiverSigmas | None = None
    discards: Discards = Discards()
    protocol: str = ""  # "nmea", "tsip", "tsip1", "dcol", "gsof", "gpsd", "sim", "rt17-spp"
    magvar_deg: float | None = None  # magnetic variation (declination) the receiver gave, + east
    position_cov_enu_m2: (
        tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]
        | None
    ) = None

    @property
    def has_position(self) -> bool:
        """True when the epoch carries a horizontal position and a 2D/3D fix."""
        return self.mode >= FixMode.FIX_2D and self.lat_deg is not None and self.lon_deg is not None

    @property
    def height_m(self) -> float | None:
        """The height the filter works in, m: above the ellipsoid where the receiver gave it or
        a geoid separation (MSL + separation), else MSL as given; None without either."""
        if self.alt_hae_m is not None:
            return self.alt_hae_m
        if self.alt_msl_m is not None:
            return self.alt_msl_m + (self.geoid_sep_m or 0.0)
        return None

    def heights_m(self) -> tuple[float | None, float | None, float | None]:
        """(height above the ellipsoid, above MSL, geoid separation), m: each one the receiver
        did not give is completed from the other two (HAE = MSL + separation)."""
        hae, msl, sep = self.alt_hae_m, self.alt_msl_m, self.geoid_sep_m
        if msl is None and hae is not None and sep is not None:
            msl = hae - sep
        if hae is None and msl is not None and sep is not None:
            hae = msl + sep
        if sep is None and hae is not None and msl is not None:
            sep = hae - msl
        return hae, msl, sep

    def velocity_enu_mps(self) -> tuple[float, float, float]:
        """(east, north, up) m/s: ``vel_enu_mps``, else speed and track (true, from north)
        and climb turned into east/north/up; NaN for what the receiver did not give."""
        if self.vel_enu_mps is not None:
            return self.vel_enu_mps
        e = n = math.nan
        if self.speed_mps is not None and self.track_deg is not None:
            t = math.radians(self.track_deg)
            e, n = self.speed_mps * math.sin(t), self.speed_mps * math.cos(t)
        elif self.speed_mps is not None and abs(self.speed_mps) < STILL_SPEED_MPS:
            # a standing receiver often leaves the track empty: a speed of (near) zero is
            # still a measurement of both horizontal components (a speed without a track
            # above it measures |v| only, and is left out)
            e = n = 0.0
        return e, n, math.nan if self.climb_mps is None else self.climb_mps
