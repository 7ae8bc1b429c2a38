"""NMEA-0183 sentence writers: GGA, RMC and GST with their checksums.

Each function returns one sentence as ASCII bytes, ``$`` to CR LF. Positions carry 7
decimals of arc minutes (about 0.2 mm), so a smoothed fix is not rounded away; times
carry centiseconds. Used by the ``sim:`` receiver and by the daemon's smoothed-NMEA
output (:mod:`markovgps.daemon.nmea_out`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable

KNOTS_PER_MPS = 3600.0 / 1852.0


def checksum(body: str) -> str:
    """The two hex digits of the XOR of ``body`` (the text between ``$`` and ``*``)."""
    value = 0
    for byte in body.encode("ascii"):
        value ^= byte
    return f"{value:02X}"


def sentence(fields: Iterable[str]) -> bytes:
    """``$`` + comma-joined ``fields`` + ``*`` checksum + CR LF, as ASCII bytes."""
    body = ",".join(fields)
    return f"${body}*{checksum(body)}\r\n".encode("ascii")


def _utc_parts(time_s: float) -> tuple[str, str]:
    """(``hhmmss.ss``, ``ddmmyy``) of POSIX seconds, rounded to the centisecond."""
    total_cs = math.floor(time_s * 100.0 + 0.5)
    seconds, cs = divmod(total_cs, 100)
    tm = time.gmtime(seconds)
    return time.strftime("%H%M%S", tm) + f".{cs:02d}", time.strftime("%d%m%y", tm)


def _angle(value_deg: float, degree_digits: int, hemispheres: str) -> tuple[str, str]:
    """NMEA ``ddmm.mmmmmmm`` (or ``dddmm...``) and its hemisphere letter."""
    hemisphere = hemispheres[0] if value_deg >= 0 else hemispheres[1]
    total_units = round(abs(value_deg) * 60.0 * 1e7)  # 1e-7 arc minutes
    degrees, minute_units = divmod(total_units, 60 * 10**7)
    minutes, fraction = divmod(minute_units, 10**7)
    return f"{degrees:0{degree_digits}d}{minutes:02d}.{fraction:07d}", hemisphere


def _num(value: float | None, decimals: int) -> str:
    return "" if value is None or not math.isfinite(value) else f"{value:.{decimals}f}"


def gga_sentence(
    *,
    time_s: float,
    lat_deg: float | None,
    lon_deg: float | None,
    quality: int,
    alt_msl_m: float | None = None,
    geoid_sep_m: float | None = None,
    satellites_used: int | None = None,
    hdop: float | None = None,
    talker: str = "GP",
) -> bytes:
    """A GGA sentence (quality as NMEA: 0 invalid, 1 GPS, 2 DGPS, 4/5 RTK, 6 DR, 8 sim)."""
    hhmmss, _ = _utc_parts(time_s)
    lat, ns = _angle(lat_deg, 2, "NS") if lat_deg is not None else ("", "")
    lon, ew = _angle(lon_deg, 3, "EW") if lon_deg is not None else ("", "")
    return sentence(
        (
            f"{talker}GGA", hhmmss, lat, ns, lon, ew, str(quality),
            "" if satellites_used is None else f"{satellites_used:02d}",
            _num(hdop, 2), _num(alt_msl_m, 3), "M", _num(geoid_sep_m, 3), "M", "", "",
        )
    )  # fmt: skip


def rmc_sentence(
    *,
    time_s: float,
    valid: bool,
    lat_deg: float | None,
    lon_deg: float | None,
    speed_mps: float | None = None,
    track_deg: float | None = None,
    mode: str = "A",
    talker: str = "GP",
) -> bytes:
    """An RMC sentence (NMEA 2.3 with the mode indicator: A, D, E, F, R, S or N)."""
    hhmmss, ddmmyy = _utc_parts(time_s)
    lat, ns = _angle(lat_deg, 2, "NS") if lat_deg is not None else ("", "")
    lon, ew = _angle(lon_deg, 3, "EW") if lon_deg is not None else ("", "")
    speed_kn = None if speed_mps is None else speed_mps * KNOTS_PER_MPS
    return sentence(
        (
            f"{talker}RMC", hhmmss, "A" if valid else "V", lat, ns, lon, ew,
            _num(speed_kn, 3), _num(track_deg, 2), ddmmyy, "", "", mode if valid else "N",
        )
    )  # fmt: skip


def gst_sentence(
    *,
    time_s: float,
    rms_m: float | None = None,
    major_m: float | None = None,
    minor_m: float | None = None,
    orient_deg: float | None = None,
    sigma_lat_m: float | None = None,
    sigma_lon_m: float | None = None,
    sigma_alt_m: float | None = None,
    talker: str = "GP",
) -> bytes:
    """A GST sentence: 1-sigma error statistics (m; orientation in degrees from true north)."""
    hhmmss, _ = _utc_parts(time_s)
    return sentence(
        (
            f"{talker}GST", hhmmss, _num(rms_m, 3), _num(major_m, 3), _num(minor_m, 3),
            _num(orient_deg, 1), _num(sigma_lat_m, 3), _num(sigma_lon_m, 3),
            _num(sigma_alt_m, 3),
        )
    )  # fmt: skip
