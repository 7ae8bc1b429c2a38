"""The magnetic variation gpsd reports in TPV ``magvar`` when the receiver gives none.

gpsd fills ``magvar`` (and ``magtrack`` from it) for every fix from its own model of the
Earth's field; strict clients (asyncio-gpsd-client) require the member. We evaluate NOAA's
World Magnetic Model (degree 12, the official coefficient files, through ``pygeomag``): the
declination D = atan2(Y, X) of the field's north (X) and east (Y) components at the fix, in
degrees, east positive (gpsd's sign). Each model is valid for five years; a date outside
every model's span takes the nearest model, extrapolated with its secular variation (the
WMM's stated accuracy, about 0.5 deg, degrades by a few tenths of a degree a year out).

Results are cached on a 0.1 deg grid and a tenth of a year: the declination changes by far
less than gpsd's printed 0.1 deg across a cell.
"""

from __future__ import annotations

import functools
import math
import time

from pygeomag import GeoMag

_MODEL_YEARS = (2010, 2015, 2020, 2025)  # first year of each WMM model pygeomag carries
_SPAN_YEARS = 5.0
_SECONDS_PER_YEAR = 365.25 * 86_400.0
_GRID_DEG = 0.1
_GRID_YEAR = 0.1


@functools.cache
def _model(base_year: int) -> GeoMag:
    return GeoMag(base_year=base_year)


def decimal_year(time_s: float) -> float:
    """POSIX seconds -> decimal year (UTC), as the WMM takes time."""
    year = time.gmtime(time_s).tm_year
    start = _posix_of_year(year)
    return year + (time_s - start) / (_posix_of_year(year + 1) - start)


def _posix_of_year(year: int) -> float:
    days = (year - 1970) * 365 + sum(
        1 for y in range(1970, year) if y % 4 == 0 and (y % 100 != 0 or y % 400 == 0)
    )
    return days * 86_400.0


def declination_deg(lat_deg: float, lon_deg: float, time_s: float) -> float | None:
    """Magnetic declination (deg, + east) at sea level at ``lat_deg``/``lon_deg`` and POSIX
    time ``time_s``; None where the horizontal field is too weak to point (the poles)."""
    if not (math.isfinite(lat_deg) and math.isfinite(lon_deg) and math.isfinite(time_s)):
        return None
    return _cached(
        round(lat_deg / _GRID_DEG),
        round(((lon_deg + 180.0) % 360.0 - 180.0) / _GRID_DEG),
        round(decimal_year(time_s) / _GRID_YEAR),
    )


@functools.lru_cache(maxsize=4096)
def _cached(lat_cell: int, lon_cell: int, year_cell: int) -> float | None:
    lat_deg = max(-90.0, min(90.0, lat_cell * _GRID_DEG))
    lon_deg = max(-180.0, min(180.0, lon_cell * _GRID_DEG))
    year = year_cell * _GRID_YEAR
    base = max((y for y in _MODEL_YEARS if y <= year), default=_MODEL_YEARS[0])
    inside = base <= year < base + _SPAN_YEARS
    result = _model(base).calculate(
        glat=lat_deg, glon=lon_deg, alt=0.0, time=year, allow_date_outside_lifespan=not inside
    )
    if result.h < 1.0:  # nT: no horizontal field to speak of
        return None
    return float(result.d)
