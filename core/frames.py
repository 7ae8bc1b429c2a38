"""WGS84 geodetic <-> ECEF <-> local east/north/up (ENU) coordinates.

All functions accept scalars or numpy arrays (broadcast together) and return
float64 arrays. Angles are degrees, lengths metres.

geodetic -> ECEF is the textbook closed form; ECEF -> geodetic is Heikkinen's
exact closed form (1982), which stays well below a millimetre from the deep
sea to GPS orbit heights and is exact at the poles (no iteration, no special
case but the poles' undefined longitude, returned as atan2's value).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

WGS84_A_M = 6_378_137.0
WGS84_F = 1.0 / 298.257_223_563
WGS84_B_M = WGS84_A_M * (1.0 - WGS84_F)
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)  # first eccentricity squared
WGS84_EP2 = WGS84_E2 / (1.0 - WGS84_E2)  # second eccentricity squared

FloatArray = NDArray[np.float64]


class _Ops:
    """The few maths functions the conversions need, for numpy arrays or for plain floats:
    one implementation serves both (the daemon converts one point per epoch, where numpy's
    per-call overhead is most of the cost)."""

    def __init__(self, sqrt, cbrt, sin, cos, atan2, maximum, radians, degrees) -> None:  # type: ignore[no-untyped-def]
        self.sqrt, self.cbrt, self.sin, self.cos = sqrt, cbrt, sin, cos
        self.atan2, self.maximum, self.radians, self.degrees = atan2, maximum, radians, degrees


_NP = _Ops(np.sqrt, np.cbrt, np.sin, np.cos, np.arctan2, np.maximum, np.radians, np.degrees)
_MATH = _Ops(
    math.sqrt, lambda v: v ** (1.0 / 3.0), math.sin, math.cos, math.atan2, max,
    math.radians, math.degrees,
)  # fmt: skip


def _to_ecef(lat_deg: Any, lon_deg: Any, h: Any, m: _Ops) -> tuple[Any, Any, Any]:
    lat = m.radians(lat_deg)
    lon = m.radians(lon_deg)
    sin_lat = m.sin(lat)
    cos_lat = m.cos(lat)
    n = WGS84_A_M / m.sqrt(1.0 - WGS84_E2 * sin_lat * sin_lat)
    x = (n + h) * cos_lat * m.cos(lon)
    y = (n + h) * cos_lat * m.sin(lon)
    z = (n * (1.0 - WGS84_E2) + h) * sin_lat
    return x, y, z


def _to_geodetic(x: Any, y: Any, z: Any, m: _Ops) -> tuple[Any, Any, Any]:
    """Heikkinen's closed form (1982)."""
    a, b, e2 = WGS84_A_M, WGS84_B_M, WGS84_E2
    p2 = x * x + y * y
    p = m.sqrt(p2)
    z2 = z * z
    f = 54.0 * b * b * z2
    g = p2 + (1.0 - e2) * z2 - e2 * (a * a - b * b)
    c = e2 * e2 * f * p2 / (g * g * g)
    s = m.cbrt(1.0 + c + m.sqrt(c * c + 2.0 * c))
    k = s + 1.0 + 1.0 / s
    pp = f / (3.0 * k * k * g * g)
    q = m.sqrt(1.0 + 2.0 * e2 * e2 * pp)
    r0 = -(pp * e2 * p) / (1.0 + q) + m.sqrt(
        m.maximum(
            0.5 * a * a * (1.0 + 1.0 / q) - pp * (1.0 - e2) * z2 / (q * (1.0 + q)) - 0.5 * pp * p2,
            0.0,
        )
    )
    t = p - e2 * r0
    u = m.sqrt(t * t + z2)
    v = m.sqrt(t * t + (1.0 - e2) * z2)
    z0 = b * b * z / (a * v)
    alt = u * (1.0 - b * b / (a * v))
    return m.degrees(m.atan2(z + WGS84_EP2 * z0, p)), m.degrees(m.atan2(y, x)), alt


def geodetic_to_ecef(
    lat_deg: ArrayLike, lon_deg: ArrayLike, alt_m: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """ECEF (x, y, z) in metres of WGS84 latitude, longitude (deg) and ellipsoidal height (m)."""
    return _to_ecef(
        np.asarray(lat_deg, dtype=np.float64),
        np.asarray(lon_deg, dtype=np.float64),
        np.asarray(alt_m, dtype=np.float64),
        _NP,
    )


def ecef_to_geodetic(
    x_m: ArrayLike, y_m: ArrayLike, z_m: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """WGS84 (lat_deg, lon_deg, alt_m) of ECEF coordinates in metres (Heikkinen's closed form).

    Valid for points farther than about 43 km from the Earth's centre.
    """
    return _to_geodetic(
        np.asarray(x_m, dtype=np.float64),
        np.asarray(y_m, dtype=np.float64),
        np.asarray(z_m, dtype=np.float64),
        _NP,
    )


def geodetic_to_ecef_scalar(
    lat_deg: float, lon_deg: float, alt_m: float
) -> tuple[float, float, float]:
    """:func:`geodetic_to_ecef` for one point, in plain floats."""
    x, y, z = _to_ecef(lat_deg, lon_deg, alt_m, _MATH)
    return float(x), float(y), float(z)


def ecef_to_geodetic_scalar(x_m: float, y_m: float, z_m: float) -> tuple[float, float, float]:
    """:func:`ecef_to_geodetic` for one point, in plain floats."""
    lat, lon, alt = _to_geodetic(x_m, y_m, z_m, _MATH)
    return float(lat), float(lon), float(alt)


def enu_rotation(lat_deg: float, lon_deg: float) -> FloatArray:
    """The 3x3 rotation taking ECEF difference vectors to local (east, north, up)."""
    lat = np.radians(lat_deg)
    lon = np.radians(lon_deg)
    sl, cl = np.sin(lat), np.cos(lat)
    so, co = np.sin(lon), np.cos(lon)
    return np.array(
        [
            [-so, co, 0.0],
            [-sl * co, -sl * so, cl],
            [cl * co, cl * so, sl],
        ]
    )


@dataclass(frozen=True, eq=False)
class LocalFrame:
    """A local east/north/up frame anchored at a WGS84 reference point.

    ``to_enu`` and ``to_geodetic`` take arrays of any matching shape; ENU
    coordinates are metres from the reference point.
    """

    lat_deg: float
    lon_deg: float
    alt_m: float

    @cached_property
    def rotation(self) -> FloatArray:
        """ECEF -> ENU rotation matrix (3x3)."""
        return enu_rotation(self.lat_deg, self.lon_deg)

    @cached_property
    def origin_ecef_m(self) -> FloatArray:
        """The reference point in ECEF (3,), metres."""
        return np.array(geodetic_to_ecef(self.lat_deg, self.lon_deg, self.alt_m))

    @cached_property
    def _scalar(self) -> tuple[tuple[float, ...], tuple[float, float, float]]:
        rot = tuple(float(v) for v in self.rotation.ravel())
        o = self.origin_ecef_m
        return rot, (float(o[0]), float(o[1]), float(o[2]))

    def enu_of(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
        """:meth:`to_enu` for one point, in plain floats (the daemon's per-epoch path)."""
        r, (ox, oy, oz) = self._scalar
        x, y, z = geodetic_to_ecef_scalar(lat_deg, lon_deg, alt_m)
        dx, dy, dz = x - ox, y - oy, z - oz
        return (
            r[0] * dx + r[1] * dy + r[2] * dz,
            r[3] * dx + r[4] * dy + r[5] * dz,
            r[6] * dx + r[7] * dy + r[8] * dz,
        )

    def geodetic_of(self, east_m: float, north_m: float, up_m: float) -> tuple[float, float, float]:
        """:meth:`to_geodetic` for one point, in plain floats."""
        r, (ox, oy, oz) = self._scalar
        x = r[0] * east_m + r[3] * north_m + r[6] * up_m + ox
        y = r[1] * east_m + r[4] * north_m + r[7] * up_m + oy
        z = r[2] * east_m + r[5] * north_m + r[8] * up_m + oz
        return ecef_to_geodetic_scalar(x, y, z)

    def to_enu(
        self, lat_deg: ArrayLike, lon_deg: ArrayLike, alt_m: ArrayLike
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(east, north, up) in metres of geodetic coordinates."""
        x, y, z = geodetic_to_ecef(lat_deg, lon_deg, alt_m)
        return self.ecef_to_enu(x, y, z)

    def ecef_to_enu(
        self, x_m: ArrayLike, y_m: ArrayLike, z_m: ArrayLike
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(east, north, up) in metres of ECEF coordinates."""
        o = self.origin_ecef_m
        d = np.stack(
            np.broadcast_arrays(
                np.asarray(x_m, dtype=np.float64) - o[0],
                np.asarray(y_m, dtype=np.float64) - o[1],
                np.asarray(z_m, dtype=np.float64) - o[2],
            )
        )
        enu = np.tensordot(self.rotation, d, axes=1)
        return enu[0], enu[1], enu[2]

    def enu_to_ecef(
        self, east_m: ArrayLike, north_m: ArrayLike, up_m: ArrayLike
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """ECEF (x, y, z) in metres of local ENU coordinates."""
        enu = np.stack(
            np.broadcast_arrays(
                np.asarray(east_m, dtype=np.float64),
                np.asarray(north_m, dtype=np.float64),
                np.asarray(up_m, dtype=np.float64),
            )
        )
        d = np.tensordot(self.rotation.T, enu, axes=1)
        o = self.origin_ecef_m
        return d[0] + o[0], d[1] + o[1], d[2] + o[2]

    def to_geodetic(
        self, east_m: ArrayLike, north_m: ArrayLike, up_m: ArrayLike
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(lat_deg, lon_deg, alt_m) of local ENU coordinates."""
        return ecef_to_geodetic(*self.enu_to_ecef(east_m, north_m, up_m))
