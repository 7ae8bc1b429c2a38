"""Dilutions of precision from the satellite geometry (what gpsd computes when a receiver
reports only some of its DOPs).

With the unit line-of-sight vectors of the satellites used, in local east/north/up,
``e_i = (cos el sin az, cos el cos az, sin el)``, the geometry matrix has rows
``G_i = (-e_i, 1)`` (position east/north/up, receiver clock) and ``Q = (G^T G)^-1`` (4 x 4,
dimensionless). Then ``xdop = sqrt(Q_ee)``, ``ydop = sqrt(Q_nn)``, ``vdop = sqrt(Q_uu)``,
``tdop = sqrt(Q_tt)``, ``hdop = sqrt(Q_ee + Q_nn)``, ``pdop = sqrt(Q_ee + Q_nn + Q_uu)`` and
``gdop = sqrt(trace Q)``. One clock term for every constellation, as gpsd does.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

# Geometry too poor to invert: G^T G's condition number above this gives no DOPs.
MAX_CONDITION = 1e12


@dataclass(frozen=True, slots=True)
class GeometryDops:
    """The seven DOPs of one satellite geometry (dimensionless)."""

    xdop: float
    ydop: float
    vdop: float
    tdop: float
    hdop: float
    pdop: float
    gdop: float


def geometry_dops(az_el_deg: Sequence[tuple[float, float]]) -> GeometryDops | None:
    """DOPs of the satellites at (azimuth, elevation) in degrees; None for fewer than four
    satellites or a geometry that does not fix position and clock (module docstring)."""
    if len(az_el_deg) < 4:
        return None
    az, el = np.radians(np.asarray(az_el_deg, dtype=float)).T
    G = np.column_stack(
        (-np.cos(el) * np.sin(az), -np.cos(el) * np.cos(az), -np.sin(el), np.ones(len(az)))
    )
    normal = G.T @ G
    if np.linalg.cond(normal) > MAX_CONDITION:
        return None
    q = np.diag(np.linalg.inv(normal))
    if np.any(q <= 0.0):
        return None
    e, n, u, t = (float(v) for v in q)
    return GeometryDops(
        xdop=e**0.5,
        ydop=n**0.5,
        vdop=u**0.5,
        tdop=t**0.5,
        hdop=(e + n) ** 0.5,
        pdop=(e + n + u) ** 0.5,
        gdop=(e + n + u + t) ** 0.5,
    )
