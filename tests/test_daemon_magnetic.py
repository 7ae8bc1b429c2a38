"""TPV magvar's model: NOAA's World Magnetic Model against NOAA's published test values."""

from __future__ import annotations

import calendar

import pytest

from markovgps.daemon.service.magnetic import decimal_year, declination_deg

# WMM2025_TEST_VALUES.txt (NOAA NCEI, public domain): decimal year, latitude, longitude (deg),
# declination (deg, east +) at height 0; published rounded to 0.01 deg
NOAA_WMM2025 = [
    (2025.0, 80.0, 0.0, 1.28),
    (2025.0, 0.0, 120.0, -0.16),
    (2025.0, -80.0, 240.0, 68.78),
    (2027.5, 80.0, 0.0, 2.59),
    (2027.5, 0.0, 120.0, -0.24),
    (2027.5, -80.0, 240.0, 68.49),
]


def _posix_of(year: float) -> float:
    whole = int(year)
    start = calendar.timegm((whole, 1, 1, 0, 0, 0))
    end = calendar.timegm((whole + 1, 1, 1, 0, 0, 0))
    return start + (year - whole) * (end - start)


@pytest.mark.parametrize(("year", "lat_deg", "lon_deg", "expected_deg"), NOAA_WMM2025)
def test_declination_matches_noaas_test_values(
    year: float, lat_deg: float, lon_deg: float, expected_deg: float
) -> None:
    time_s = _posix_of(year)
    assert decimal_year(time_s) == pytest.approx(year, abs=1e-9)
    got = declination_deg(lat_deg, lon_deg, time_s)
    assert got is not None
    assert got == pytest.approx(expected_deg, abs=0.006)  # the table's rounding, and a margin


def test_declination_outside_the_models_and_at_bad_input() -> None:
    # 2001 precedes every model: the earliest is extrapolated (a Garmin in New Zealand said
    # 24.1 E in its RMC that year; the WMM's stated accuracy is about 0.5 deg)
    old = declination_deg(-45.4576, 167.1527, calendar.timegm((2001, 6, 6, 22, 53, 8)))
    assert old is not None and abs(old - 24.1) < 1.0
    assert declination_deg(float("nan"), 0.0, 0.0) is None
