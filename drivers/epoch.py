"""The epoch: one receiver fix per receiver time tag, as the drivers deliver it.

Every driver (NMEA, TSIP, Trimble Data Collector/GSOF, gpsd upstream, sim) turns
receiver bytes into :class:`Epoch` values. An epoch is immutable; a field the
receiver did not report is ``None`` (never a made-up number).

Units are in the names: degrees, metres, metres per second, seconds.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass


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
    the filter uses them only to scale its white-noise R (see core/filters.py).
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
    protocol: str = ""  # "nmea", "tsip", "tsip1", "dcol", "gsof", "gpsd", "sim"

    @property
    def ellipsoidal_height_m(self) -> float | None:
        """Height above the WGS84 ellipsoid: the receiver's, else its MSL height plus its geoid
        separation; None when it gave neither (an MSL height alone is not an ellipsoidal one)."""
        if self.alt_hae_m is not None:
            return self.alt_hae_m
        if self.alt_msl_m is not None and self.geoid_sep_m is not None:
            return self.alt_msl_m + self.geoid_sep_m
        return None

    @property
    def has_position(self) -> bool:
        """True when the epoch carries a horizontal position and a 2D/3D fix."""
        return self.mode >= FixMode.FIX_2D and self.lat_deg is not None and self.lon_deg is not None
