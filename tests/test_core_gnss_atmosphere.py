"""Klobuchar and Saastamoinen delays against values worked by hand from their definitions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from markovgps.core.gnss.atmosphere import klobuchar_delay_m, saastamoinen_delay_m
from markovgps.core.gnss.constants import SPEED_OF_LIGHT_MPS
from markovgps.core.gnss.types import IonUtc

ALPHA0_S = 2.0e-8


def _ion(alpha: tuple[float, float, float, float]) -> IonUtc:
    return IonUtc(alpha, (86_400.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, 16.0, 16.0, 0.0, 0, 0, 0)


ZENITH = np.array([math.pi / 2])
NORTH = np.array([0.0])
# obliquity factor at the zenith, 1 + 16 (0.53 - 0.5)^3 (IS-GPS-200 Figure 20-4)
F_ZENITH = 1.0 + 16.0 * 0.03**3


def test_klobuchar_night_is_the_5_ns_floor() -> None:
    # 02:00 local time at longitude 0 (local = 43200 lambda_i + t): x far outside +-1.57
    delay = klobuchar_delay_m(_ion((ALPHA0_S, 0, 0, 0)), 0.0, 0.0, NORTH, ZENITH, 7_200.0)
    assert delay[0] == pytest.approx(SPEED_OF_LIGHT_MPS * 5e-9 * F_ZENITH, rel=1e-12)


def test_klobuchar_peak_at_14_h_local_adds_the_amplitude() -> None:
    # 14:00 local (x = 0): 5 ns + AMP; with alpha1..3 = 0 the amplitude is alpha0 itself
    delay = klobuchar_delay_m(_ion((ALPHA0_S, 0, 0, 0)), 0.0, 0.0, NORTH, ZENITH, 50_400.0)
    assert delay[0] == pytest.approx(SPEED_OF_LIGHT_MPS * (5e-9 + ALPHA0_S) * F_ZENITH, rel=1e-12)


def test_klobuchar_negative_amplitude_is_clipped_and_low_elevation_is_larger() -> None:
    night = SPEED_OF_LIGHT_MPS * 5e-9 * F_ZENITH
    clipped = klobuchar_delay_m(_ion((-ALPHA0_S, 0, 0, 0)), 0.0, 0.0, NORTH, ZENITH, 50_400.0)
    assert clipped[0] == pytest.approx(night, rel=1e-12)
    el = np.radians([90.0, 30.0, 10.0])
    slant = klobuchar_delay_m(_ion((ALPHA0_S, 0, 0, 0)), 0.0, 0.0, np.zeros(3), el, 50_400.0)
    assert slant[0] < slant[1] < slant[2] < 3.1 * slant[0]  # obliquity F <= 3.1 at 10 deg


def test_saastamoinen_zenith_at_sea_level() -> None:
    # hydrostatic: 0.0022768 * 1013.25 hPa / (1 - 0.00266 cos 90 deg) = 2.3070 m at 45 deg;
    # wet, 70 % humidity at 15 C: e = 6.108 * 0.7 * exp((17.15*288.16 - 4684)/(288.16-38.45))
    # = 12.01 hPa, times 0.002277 * (1255 / 288.16 + 0.05) = 0.1205 m
    zenith = saastamoinen_delay_m(math.radians(45.0), 0.0, ZENITH)
    assert zenith[0] == pytest.approx(2.3070 + 0.1205, abs=2e-3)


def test_saastamoinen_maps_with_one_over_sine_and_stops_outside_the_troposphere() -> None:
    el = np.radians([90.0, 30.0, 15.0])
    delays = saastamoinen_delay_m(0.6, 250.0, el)
    np.testing.assert_allclose(delays[1:] / delays[0], 1.0 / np.sin(el[1:]), rtol=1e-12)
    assert saastamoinen_delay_m(0.6, 250.0, ZENITH)[0] < saastamoinen_delay_m(0.6, 0.0, ZENITH)[0]
    assert saastamoinen_delay_m(0.6, 20_000.0, ZENITH)[0] == 0.0
    assert saastamoinen_delay_m(0.6, 250.0, np.array([-0.1]))[0] == 0.0
