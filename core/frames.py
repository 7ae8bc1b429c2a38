"""WGS84 geodetic <-> ECEF <-> local east/north/up (ENU) coordinates.

All functions accept scalars or numpy arrays (broadcast together) and return
float64 arrays. Angles are degrees, lengths metres.

geodetic -> ECEF is the textbook closed form; ECEF -> geodetic is Heikkinen's
exact closed form (1982), which stays well below a millimetre from the deep
sea to GPS orbit heights and is exact at the poles (no iteration, no special
case but the poles' undefined longitude, returned as atan2's value).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

WGS84_A_M = 6_378_137.0
WGS84_F = 1.0 / 298.257_223_563
WGS84_B_M = WGS84_A_M * (1.0 - WGS84_F)
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)  # first eccentricity squared
WGS84_EP2 = WGS84_E2 / (1.0 - WGS84_E2)  # second eccentricity squared

FloatArray = NDArray[np.float64]


def geodetic_to_ecef(
    lat_deg: ArrayLike, lon_deg: ArrayLike, alt_m: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """ECEF (x, y, z) in metres of WGS84 latitude, longitude (deg) and ellipsoidal height (m)."""
    lat = np.radians(np.asarray(lat_deg, dtype=np.float64))
    lon = np.radians(np.asarray(lon_deg, dtype=np.float64))
    h = np.asarray(alt_m, dtype=np.float64)
    sin_lat = np.sin(lat)
    cos_lat = np.cos(lat)
    n = WGS84_A_M / np.sqrt(1.0 - WGS84_E2 * sin_lat * sin_lat)
    x = (n + h) * cos_lat * np.cos(lon)
    y = (n + h) * cos_lat * np.sin(lon)
    z = (n * (1.0 - WGS84_E2) + h) * sin_lat
    return x, y, z


def ecef_to_geodetic(
    x_m: ArrayLike, y_m: ArrayLike, z_m: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """WGS84 (lat_deg, lon_deg, alt_m) of ECEF coordinates in metres (Heikkinen's closed form).

    Valid for points farther than about 43 km from the Earth's centre.
    """
    x = np.asarray(x_m, dtype=np.float64)
    y = np.asarray(y_m, dtype=np.float64)
    z = np.asarray(z_m, dtype=np.float64)
    a, b, e2 = WGS84_A_M, WGS84_B_M, WGS84_E2
    p2 = x * x + y * y
    p = np.sqrt(p2)
    z2 = z * z
    f = 54.0 * b * b * z2
    g = p2 + (1.0 - e2) * z2 - e2 * (a * a - b * b)
    c = e2 * e2 * f * p2 / (g * g * g)
    s = np.cbrt(1.0 + c + np.sqrt(c * c + 2.0 * c))
    k = s + 1.0 + 1.0 / s
    pp = f / (3.0 * k * k * g * g)
    q = np.sqrt(1.0 + 2.0 * e2 * e2 * pp)
    r0 = -(pp * e2 * p) / (1.0 + q) + np.sqrt(
        np.maximum(
            0.5 * a * a * (1.0 + 1.0 / q) - pp * (1.0 - e2) * z2 / (q * (1.0 + q)) - 0.5 * pp * p2,
            0.0,
        )
    )
    t = p - e2 * r0
    u = np.sqrt(t * t + z2)
    v = np.sqrt(t * t + (1.0 - e2) * z2)
    z0 = b * b * z / (a * v)
    alt = u * (1.0 - b * b / (a * v))
    lat = np.arctan2(z + WGS84_EP2 * z0, p)
    lon = np.arctan2(y, x)
    return np.degrees(lat), np.degrees(lon), alt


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

    @property
    def rotation(self) -> FloatArray:
        """ECEF -> ENU rotation matrix (3x3)."""
        return enu_rotation(self.lat_deg, self.lon_deg)

    @property
    def origin_ecef_m(self) -> FloatArray:
        """The reference point in ECEF (3,), metres."""
        return np.array(geodetic_to_ecef(self.lat_deg, self.lon_deg, self.alt_m))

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
