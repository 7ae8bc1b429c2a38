"""Signal delays in the atmosphere: Klobuchar ionosphere and Saastamoinen troposphere.

Both take arrays over satellites (azimuth and elevation in radians) and one receiver
position (geodetic latitude/longitude in radians, ellipsoidal height in metres), and
return the delay on L1 in metres.

* :func:`klobuchar_delay_m`: the broadcast model of IS-GPS-200 20.3.3.5.2.5 (Figure
  20-4) with the ION alpha/beta of :class:`~markovgps.core.gnss.types.IonUtc`,
  evaluated in semicircles as the ICD writes it.
* :func:`saastamoinen_delay_m`: Saastamoinen's zenith delays (hydrostatic
  ``0.0022768 P / (1 - 0.00266 cos 2 phi - 0.00028 h_km)`` and wet
  ``0.002277 (1255 / T + 0.05) e``) mapped with ``1 / sin(elevation)``, with a standard
  atmosphere: ``P = 1013.25 (1 - 2.2557e-5 h)^5.2568`` hPa, ``T = 15 C - 6.5 K/km h``
  and a relative humidity of 0.7 for the water vapour pressure
  ``e = 6.108 RH exp((17.15 T - 4684) / (T - 38.45))`` hPa. This is the model and
  the constants of RTKLIB's ``tropmodel`` as its ``pntpos`` calls it (humidity 0.7,
  the ellipsoidal height taken for the height above sea level, heights below 0 m
  taken as 0 m, no delay outside -100 m .. 10 km or below the horizon).
"""

from __future__ import annotations

import numpy as np

from .constants import GPS_PI, SPEED_OF_LIGHT_MPS
from .ephemeris import FloatArray
from .types import IonUtc

STANDARD_HUMIDITY = 0.7
TROPOSPHERE_MIN_HEIGHT_M = -100.0
TROPOSPHERE_MAX_HEIGHT_M = 10_000.0


def klobuchar_delay_m(
    ion: IonUtc,
    lat_rad: float,
    lon_rad: float,
    azimuth_rad: FloatArray,
    elevation_rad: FloatArray,
    tow_s: float,
) -> FloatArray:
    """L1 ionospheric delay (m) of the broadcast Klobuchar model at GPS time of week
    ``tow_s`` (IS-GPS-200 Figure 20-4; the L2 delay is ``GAMMA_L1_L2`` times it)."""
    el_sc = elevation_rad / GPS_PI
    psi = 0.0137 / (el_sc + 0.11) - 0.022  # earth-centred angle, semicircles
    phi_i = np.clip(lat_rad / GPS_PI + psi * np.cos(azimuth_rad), -0.416, 0.416)
    lambda_i = lon_rad / GPS_PI + psi * np.sin(azimuth_rad) / np.cos(phi_i * GPS_PI)
    phi_m = phi_i + 0.064 * np.cos((lambda_i - 1.617) * GPS_PI)  # geomagnetic latitude
    local_s = np.mod(43_200.0 * lambda_i + tow_s, 86_400.0)
    obliquity = 1.0 + 16.0 * (0.53 - el_sc) ** 3
    a0, a1, a2, a3 = ion.alpha
    b0, b1, b2, b3 = ion.beta
    amplitude_s = np.maximum(a0 + phi_m * (a1 + phi_m * (a2 + phi_m * a3)), 0.0)
    period_s = np.maximum(b0 + phi_m * (b1 + phi_m * (b2 + phi_m * b3)), 72_000.0)
    x = 2.0 * GPS_PI * (local_s - 50_400.0) / period_s
    x2 = x * x
    day = np.where(np.abs(x) < 1.57, amplitude_s * (1.0 - x2 / 2.0 + x2 * x2 / 24.0), 0.0)
    return np.asarray(SPEED_OF_LIGHT_MPS * obliquity * (5e-9 + day), dtype=np.float64)


def saastamoinen_delay_m(
    lat_rad: float,
    height_m: float,
    elevation_rad: FloatArray,
    humidity: float = STANDARD_HUMIDITY,
) -> FloatArray:
    """Slant tropospheric delay (m) of Saastamoinen's model in a standard atmosphere."""
    if not TROPOSPHERE_MIN_HEIGHT_M <= height_m <= TROPOSPHERE_MAX_HEIGHT_M:
        return np.zeros_like(elevation_rad)
    h_m = max(height_m, 0.0)
    pressure_hpa = 1013.25 * (1.0 - 2.2557e-5 * h_m) ** 5.2568
    temperature_k = 15.0 - 6.5e-3 * h_m + 273.16
    vapour_hpa = (
        6.108 * humidity * np.exp((17.15 * temperature_k - 4684.0) / (temperature_k - 38.45))
    )
    sin_el = np.sin(elevation_rad)
    safe = np.where(sin_el > 0.0, sin_el, 1.0)
    hydrostatic = (
        0.0022768 * pressure_hpa / (1.0 - 0.00266 * np.cos(2.0 * lat_rad) - 0.00028 * h_m / 1e3)
    )
    wet = 0.002277 * (1255.0 / temperature_k + 0.05) * vapour_hpa
    return np.asarray(np.where(sin_el > 0.0, (hydrostatic + wet) / safe, 0.0), dtype=np.float64)
