"""WGS84 frames: round trips within 1 mm everywhere, poles and antimeridian included."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from markovgps.core.frames import (
    WGS84_A_M,
    WGS84_B_M,
    LocalFrame,
    ecef_to_geodetic,
    geodetic_to_ecef,
)

lat = st.floats(-90.0, 90.0)
lon = st.floats(-180.0, 180.0)
alt = st.floats(-11_000.0, 30_000_000.0)  # the deep sea to above GPS orbits


def test_known_points() -> None:
    x, y, z = geodetic_to_ecef(0.0, 0.0, 0.0)
    assert (float(x), float(y), float(z)) == (WGS84_A_M, 0.0, 0.0)
    x, y, z = geodetic_to_ecef(90.0, 0.0, 0.0)
    assert abs(float(x)) < 1e-9 and abs(float(z) - WGS84_B_M) < 1e-6
    la, lo, h = ecef_to_geodetic(0.0, 0.0, WGS84_B_M + 100.0)
    assert float(la) == 90.0 and abs(float(h) - 100.0) < 1e-6
    la, lo, h = ecef_to_geodetic(0.0, 0.0, -(WGS84_B_M + 5.0))
    assert float(la) == -90.0 and abs(float(h) - 5.0) < 1e-6
    # a surveyed point: the IGS station WTZR (Wettzell), ECEF from its published coordinates
    la, lo, h = ecef_to_geodetic(4075580.3, 931853.9, 4801568.2)
    assert abs(float(la) - 49.1442) < 1e-3 and abs(float(lo) - 12.8789) < 1e-3
    assert abs(float(h) - 666.0) < 1.0


@settings(max_examples=400, derandomize=True, deadline=None)
@given(lat, lon, alt)
def test_geodetic_ecef_round_trip_within_a_millimetre(la: float, lo: float, h: float) -> None:
    x, y, z = geodetic_to_ecef(la, lo, h)
    la2, lo2, h2 = ecef_to_geodetic(x, y, z)
    x2, y2, z2 = geodetic_to_ecef(la2, lo2, h2)
    assert float(np.sqrt((x - x2) ** 2 + (y - y2) ** 2 + (z - z2) ** 2)) < 1e-3
    assert abs(float(h2) - h) < 1e-3
    assert abs(float(la2) - la) < 1e-8


def test_antimeridian_and_poles_vectorised() -> None:
    la = np.array([89.999999, 90.0, -90.0, 0.0, 45.0, -45.0, 10.0])
    lo = np.array([180.0, 0.0, 123.0, -180.0, 179.9999999, -179.9999999, 180.0])
    h = np.array([10.0, 0.0, -50.0, 3.0, 2.0e7, 100.0, 0.0])
    x, y, z = geodetic_to_ecef(la, lo, h)
    la2, lo2, h2 = ecef_to_geodetic(x, y, z)
    back = np.array(geodetic_to_ecef(la2, lo2, h2))
    assert np.max(np.linalg.norm(back - np.array([x, y, z]), axis=0)) < 1e-3
    # longitude is continuous across the antimeridian (mod 360)
    d = (lo2 - lo + 180.0) % 360.0 - 180.0
    assert np.all(np.abs(d[np.abs(la) < 90.0]) < 1e-8)


@settings(max_examples=200, derandomize=True, deadline=None)
@given(
    lat,
    lon,
    st.floats(-500.0, 9000.0),
    st.floats(-5e4, 5e4),
    st.floats(-5e4, 5e4),
    st.floats(-2e3, 2e3),
)
def test_enu_round_trip(la: float, lo: float, h: float, e: float, n: float, u: float) -> None:
    frame = LocalFrame(la, lo, h)
    la2, lo2, h2 = frame.to_geodetic(e, n, u)
    e2, n2, u2 = frame.to_enu(la2, lo2, h2)
    assert abs(float(e2) - e) < 1e-3 and abs(float(n2) - n) < 1e-3 and abs(float(u2) - u) < 1e-3


def test_enu_axes_point_east_north_up() -> None:
    frame = LocalFrame(48.0, 11.0, 500.0)
    e, n, u = frame.to_enu(48.0 + 1e-4, 11.0, 500.0)  # a bit north
    assert float(n) > 11.0 and abs(float(e)) < 1e-6 and abs(float(u)) < 1e-2
    e, n, u = frame.to_enu(48.0, 11.0 + 1e-4, 500.0)  # a bit east
    assert float(e) > 7.0 and abs(float(n)) < 1e-3
    e, n, u = frame.to_enu(48.0, 11.0, 510.0)
    assert abs(float(u) - 10.0) < 1e-9 and abs(float(e)) < 1e-9
    r = frame.rotation
    assert np.allclose(r @ r.T, np.eye(3), atol=1e-15)


@settings(max_examples=200, derandomize=True, deadline=None)
@given(lat, lon, st.floats(-500.0, 9000.0), st.floats(-5e4, 5e4), st.floats(-5e4, 5e4))
def test_scalar_path_equals_the_array_path(
    la: float, lo: float, h: float, e: float, n: float
) -> None:
    frame = LocalFrame(la, lo, h)
    lat2, lon2, h2 = frame.to_geodetic(e, n, 3.0)
    assert np.allclose(frame.geodetic_of(e, n, 3.0), (lat2, lon2, h2), rtol=0, atol=1e-9)
    assert np.allclose(frame.enu_of(float(lat2), float(lon2), float(h2)), (e, n, 3.0), atol=1e-6)
    assert np.allclose(
        frame.enu_of(float(lat2), float(lon2), float(h2)),
        [float(v) for v in frame.to_enu(lat2, lon2, h2)],
        atol=1e-9,
    )
