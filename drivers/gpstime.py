"""GPS time (week, time of week) to UTC, with leap seconds.

GPS time started 1980-01-06 00:00:00 UTC and does not count leap seconds;
UTC = GPS - leap_s. Receivers broadcast the current offset (TSIP 0x41, GSOF 16,
the GPS navigation message); :data:`LEAP_SECONDS` is the fallback table.
"""

from __future__ import annotations

from markovgps.core.gnss.constants import SECONDS_PER_WEEK

__all__ = [
    "GPS_EPOCH_UNIX_S",
    "LEAP_SECONDS",
    "SECONDS_PER_WEEK",  # core's, re-exported for the decoders
    "gps_to_unix_s",
    "leap_seconds_at_gps",
    "resolve_week_rollover",
]

GPS_EPOCH_UNIX_S = 315_964_800  # 1980-01-06T00:00:00Z as POSIX seconds

# (first POSIX second at which the offset applies, GPS - UTC in seconds)
LEAP_SECONDS: tuple[tuple[int, int], ...] = (
    (315_964_800, 0),
    (362_793_600, 1),  # 1981-07-01
    (394_329_600, 2),  # 1982-07-01
    (425_865_600, 3),  # 1983-07-01
    (489_024_000, 4),  # 1985-07-01
    (567_993_600, 5),  # 1988-01-01
    (631_152_000, 6),  # 1990-01-01
    (662_688_000, 7),  # 1991-01-01
    (709_948_800, 8),  # 1992-07-01
    (741_484_800, 9),  # 1993-07-01
    (773_020_800, 10),  # 1994-07-01
    (820_454_400, 11),  # 1996-01-01
    (867_715_200, 12),  # 1997-07-01
    (915_148_800, 13),  # 1999-01-01
    (1_136_073_600, 14),  # 2006-01-01
    (1_230_768_000, 15),  # 2009-01-01
    (1_341_100_800, 16),  # 2012-07-01
    (1_435_708_800, 17),  # 2015-07-01
    (1_483_228_800, 18),  # 2017-01-01
)


def leap_seconds_at_gps(gps_s: float) -> int:
    """GPS - UTC (s) in force at ``gps_s`` seconds of GPS time since the GPS epoch."""
    unix_guess = gps_s + GPS_EPOCH_UNIX_S
    leap = 0
    for start_unix_s, offset_s in LEAP_SECONDS:
        if unix_guess - offset_s >= start_unix_s:
            leap = offset_s
    return leap


def gps_to_unix_s(week: int, tow_s: float, leap_s: int | None = None) -> float:
    """POSIX UTC seconds for GPS ``week`` (full, not mod 1024) and time of week ``tow_s``.

    ``leap_s`` is the receiver's GPS-UTC offset; ``None`` uses the table.
    """
    gps_s = week * SECONDS_PER_WEEK + tow_s
    if leap_s is None:
        leap_s = leap_seconds_at_gps(gps_s)
    return GPS_EPOCH_UNIX_S + gps_s - leap_s


def resolve_week_rollover(week_mod_1024: int, reference_unix_s: float) -> int:
    """The full GPS week nearest ``reference_unix_s`` whose value mod 1024 is ``week_mod_1024``.

    Receivers with a 10-bit week (older TSIP units) roll over every 19.6 years;
    the reference is a date known to be close (a log's ``# Date:`` or build date).
    """
    ref_week = (reference_unix_s - GPS_EPOCH_UNIX_S) / SECONDS_PER_WEEK
    base = int(ref_week) - int(ref_week) % 1024
    candidates = (base - 1024 + week_mod_1024, base + week_mod_1024, base + 1024 + week_mod_1024)
    return min(candidates, key=lambda w: abs(w - ref_week))
