"""Satellites in view: the value behind gpsd's SKY report.

A :class:`Sky` is assembled per receiver cycle from NMEA GSV/GSA (or TSIP satellite
packets). Units are in the names; a field the receiver did not report is ``None``.
"""

from __future__ import annotations

from dataclasses import dataclass

from .epoch import Dops


@dataclass(frozen=True, slots=True)
class Satellite:
    """One satellite as the receiver reported it.

    ``gnss`` names the constellation ("GP" GPS/SBAS/QZSS numbering, "GL" GLONASS,
    "GA" Galileo, "GB"/"BD" BeiDou, "GQ"/"QZ" QZSS, "GI" NavIC, "GN" mixed) as given by
    the NMEA talker or the binary protocol; ``prn`` is the number the receiver used.
    """

    gnss: str
    prn: int
    elevation_deg: float | None = None
    azimuth_deg: float | None = None
    snr_dbhz: float | None = None
    used: bool = False


@dataclass(frozen=True, slots=True)
class Sky:
    """Satellites in view for one receiver cycle (``time_s`` POSIX UTC, or ``None``)."""

    device: str
    time_s: float | None
    satellites: tuple[Satellite, ...] = ()
    dops: Dops | None = None
    satellites_used: int | None = None
    protocol: str = ""
