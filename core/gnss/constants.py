"""Physical constants of GPS positioning, as IS-GPS-200 states them (SI units)."""

from __future__ import annotations

SPEED_OF_LIGHT_MPS = 299_792_458.0
GM_EARTH_M3_PER_S2 = 3.986_005e14  # WGS-84 value of IS-GPS-200 (not the 3.986004418e14 of EGM)
EARTH_ROTATION_RAD_PER_S = 7.292_115_146_7e-5
RELATIVITY_F_S_PER_SQRT_M = -4.442_807_633e-10  # F = -2 sqrt(mu) / c^2 (IS-GPS-200 20.3.3.3.3.1)
GPS_PI = 3.141_592_653_589_8  # the value IS-GPS-200 tells users to take for semicircles
SECONDS_PER_WEEK = 604_800
HALF_WEEK_S = 302_400

L1_HZ = 1_575.42e6
L2_HZ = 1_227.60e6
L1_WAVELENGTH_M = SPEED_OF_LIGHT_MPS / L1_HZ
GAMMA_L1_L2 = (L1_HZ / L2_HZ) ** 2  # (77/60)^2: ionospheric delay on L2 / on L1
