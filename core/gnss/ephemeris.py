"""GPS broadcast ephemeris -> satellite position, velocity and clock (IS-GPS-200 20.3.3.4.3).

Times are *GPS seconds*: seconds since the GPS epoch (1980-01-06 00:00 GPST),
``week * 604800 + seconds of week``, so the week crossover of IS-GPS-200's
``t_k`` ("t_k = t - t_oe, corrected by +-604800 s") is a plain subtraction once the
ephemeris' t_oe and t_oc are placed in the right week (:func:`toe_gps_s`).

:func:`satellite_states` evaluates many ephemerides at once (numpy arrays, one row
per satellite):

* Kepler's equation ``M = E - e sin E`` by Newton iteration to 1e-13 rad;
* the position in ECEF at the given GPS time (no earth rotation during the signal's
  flight: that is the receiver side's Sagnac term, :mod:`.spp`);
* the velocity, the analytic time derivative of the same equations;
* the clock bias ``af0 + af1 dt + af2 dt^2 + F e sqrt(A) sin E`` (with the
  relativistic term, IS-GPS-200 20.3.3.3.3.1), and its drift. TGD is not applied
  here: it depends on the signal (L1 single-frequency users subtract it; the L1/L2
  ionosphere-free combination needs none), so it is returned beside the clock.

:class:`EphemerisStore` keeps the latest ephemeris per PRN and IODE and selects the
one for a time: healthy, t_oe nearest to the time, within the fit interval (half of
the 4-hour fit interval, 2 h, as RTKLIB's ``MAXDTOE``; 3 h when the fit interval flag
says "more than 4 hours").
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .constants import (
    EARTH_ROTATION_RAD_PER_S,
    GM_EARTH_M3_PER_S2,
    HALF_WEEK_S,
    RELATIVITY_F_S_PER_SQRT_M,
    SECONDS_PER_WEEK,
)
from .types import GpsEphemeris

FloatArray = NDArray[np.float64]

KEPLER_TOLERANCE_RAD = 1e-13
KEPLER_MAX_ITERATIONS = 30
FIT_HALF_INTERVAL_S = 7_200.0  # fit interval flag 0: 4 h fit, t_oe +- 2 h
EXTENDED_FIT_HALF_INTERVAL_S = 10_800.0  # fit interval flag 1: > 4 h
MAX_EPHEMERIDES_PER_PRN = 6

# IS-GPS-200 20.3.3.3.1.3: nominal URA (m) of each URA index (the upper bound of its range)
URA_M = (2.4, 3.4, 4.85, 6.85, 9.65, 13.65, 24.0, 48.0, 96.0, 192.0, 384.0, 768.0, 1536.0)
URA_UNKNOWN_M = 6144.0


def _in_week_of(seconds_of_week: float, week: int, reference_tow_s: float) -> float:
    """GPS seconds of ``seconds_of_week`` in the week that puts it within half a week of
    ``reference_tow_s`` of ``week`` (IS-GPS-200's crossover rule)."""
    dt = seconds_of_week - reference_tow_s
    if dt > HALF_WEEK_S:
        week -= 1
    elif dt < -HALF_WEEK_S:
        week += 1
    return float(week * SECONDS_PER_WEEK + seconds_of_week)


def toe_gps_s(eph: GpsEphemeris) -> float:
    """The ephemeris' reference time t_oe in GPS seconds (``week`` is the transmission week,
    so a t_oe more than half a week from the transmission time lies in the next or
    previous week)."""
    return _in_week_of(eph.toe_s, eph.week, eph.tow_s)


def ura_variance_m2(eph: GpsEphemeris) -> float:
    """The square of the nominal user range accuracy of the ephemeris' URA index (m^2)."""
    index = eph.ura_index
    ura = URA_M[index] if 0 <= index < len(URA_M) else URA_UNKNOWN_M
    return ura * ura


@dataclass(frozen=True, slots=True, eq=False)
class SatelliteStates:
    """Satellites' states at their transmit times, one row per satellite (n rows).

    ``position_ecef_m`` (n, 3) and ``velocity_ecef_mps`` (n, 3) are in the ECEF frame
    of the transmit time; ``clock_bias_s`` (n,) includes the relativistic correction
    and not TGD, ``clock_drift_s_per_s`` (n,); ``tgd_s`` (n,) is the broadcast group
    delay and ``ura_variance_m2`` (n,) the variance of the broadcast URA.
    """

    prns: tuple[int, ...]
    position_ecef_m: FloatArray
    velocity_ecef_mps: FloatArray
    clock_bias_s: FloatArray
    clock_drift_s_per_s: FloatArray
    tgd_s: FloatArray
    ura_variance_m2: FloatArray


# Column order of the packed ephemeris rows.
_COLUMNS = (
    "toe",
    "toc",
    "toe_sow",
    "sqrt_a",
    "e",
    "dn",
    "m0",
    "omega",
    "cuc",
    "cus",
    "crc",
    "crs",
    "cic",
    "cis",
    "i0",
    "idot",
    "omega0",
    "omega_dot",
    "af0",
    "af1",
    "af2",
    "tgd",
    "ura_var",
)
_C = {name: i for i, name in enumerate(_COLUMNS)}


def pack(eph: GpsEphemeris) -> FloatArray:
    """One ephemeris as a row of floats in the order :func:`satellite_states` reads."""
    return np.array(
        [
            toe_gps_s(eph),
            _in_week_of(eph.toc_s, eph.week, eph.tow_s),
            float(eph.toe_s),
            eph.sqrt_a_sqrt_m,
            eph.eccentricity,
            eph.delta_n_rad_per_s,
            eph.m0_rad,
            eph.omega_rad,
            eph.cuc_rad,
            eph.cus_rad,
            eph.crc_m,
            eph.crs_m,
            eph.cic_rad,
            eph.cis_rad,
            eph.i0_rad,
            eph.idot_rad_per_s,
            eph.omega0_rad,
            eph.omega_dot_rad_per_s,
            eph.af0_s,
            eph.af1_s_per_s,
            eph.af2_s_per_s2,
            eph.tgd_s,
            ura_variance_m2(eph),
        ]
    )


def clock_polynomial_s(rows: FloatArray, t_gps_s: FloatArray) -> FloatArray:
    """``af0 + af1 dt + af2 dt^2``, dt = t - t_oc (s), without the relativistic term: what
    a receiver needs to turn the satellite's time into GPS time before the full
    evaluation (the relativistic term changes the transmit time by nanoseconds)."""
    dt = t_gps_s - rows[:, _C["toc"]]
    return np.asarray(
        rows[:, _C["af0"]] + dt * (rows[:, _C["af1"]] + dt * rows[:, _C["af2"]]),
        dtype=np.float64,
    )


def satellite_states(prns: Sequence[int], rows: FloatArray, t_gps_s: FloatArray) -> SatelliteStates:
    """The states of the satellites whose packed ephemerides are ``rows`` (n, 23) at the
    GPS times ``t_gps_s`` (n,) (IS-GPS-200 Table 20-IV and its derivative)."""
    (
        toe, toc, toe_sow, sqrt_a, e, dn, m0, omega, cuc, cus, crc, crs, cic, cis, i0, idot,
        omega0, omega_dot, af0, af1, af2, tgd, ura_var,
    ) = rows.T  # fmt: skip
    a = sqrt_a * sqrt_a
    tk = t_gps_s - toe
    mean_motion = np.sqrt(GM_EARTH_M3_PER_S2 / (a * a * a)) + dn
    mean_anomaly = m0 + mean_motion * tk
    ecc_anomaly = mean_anomaly.copy()
    for _ in range(KEPLER_MAX_ITERATIONS):
        step = (ecc_anomaly - e * np.sin(ecc_anomaly) - mean_anomaly) / (
            1.0 - e * np.cos(ecc_anomaly)
        )
        ecc_anomaly -= step
        if float(np.abs(step).max(initial=0.0)) < KEPLER_TOLERANCE_RAD:
            break
    sin_e, cos_e = np.sin(ecc_anomaly), np.cos(ecc_anomaly)
    one_minus = 1.0 - e * cos_e
    ecc_rate = mean_motion / one_minus
    root = np.sqrt(1.0 - e * e)
    true_anomaly = np.arctan2(root * sin_e, cos_e - e)
    true_rate = ecc_rate * root / one_minus
    phi = true_anomaly + omega
    s2, c2 = np.sin(2.0 * phi), np.cos(2.0 * phi)
    u = phi + cus * s2 + cuc * c2
    radius = a * one_minus + crs * s2 + crc * c2
    incl = i0 + idot * tk + cis * s2 + cic * c2
    u_rate = true_rate * (1.0 + 2.0 * (cus * c2 - cuc * s2))
    radius_rate = a * e * sin_e * ecc_rate + 2.0 * true_rate * (crs * c2 - crc * s2)
    incl_rate = idot + 2.0 * true_rate * (cis * c2 - cic * s2)
    node_rate = omega_dot - EARTH_ROTATION_RAD_PER_S
    node = omega0 + node_rate * tk - EARTH_ROTATION_RAD_PER_S * toe_sow
    cu, su = np.cos(u), np.sin(u)
    xp, yp = radius * cu, radius * su
    xp_rate = radius_rate * cu - radius * u_rate * su
    yp_rate = radius_rate * su + radius * u_rate * cu
    cn, sn = np.cos(node), np.sin(node)
    ci, si = np.cos(incl), np.sin(incl)
    n = rows.shape[0]
    position = np.empty((n, 3))
    velocity = np.empty((n, 3))
    x = position[:, 0] = xp * cn - yp * ci * sn
    y = position[:, 1] = xp * sn + yp * ci * cn
    position[:, 2] = yp * si
    velocity[:, 0] = xp_rate * cn - yp_rate * ci * sn + yp * si * incl_rate * sn - node_rate * y
    velocity[:, 1] = xp_rate * sn + yp_rate * ci * cn - yp * si * incl_rate * cn + node_rate * x
    velocity[:, 2] = yp_rate * si + yp * ci * incl_rate
    dt = t_gps_s - toc
    relativity = RELATIVITY_F_S_PER_SQRT_M * e * sqrt_a
    return SatelliteStates(
        prns=tuple(prns),
        position_ecef_m=position,
        velocity_ecef_mps=velocity,
        clock_bias_s=af0 + dt * (af1 + dt * af2) + relativity * sin_e,
        clock_drift_s_per_s=af1 + 2.0 * af2 * dt + relativity * cos_e * ecc_rate,
        tgd_s=tgd.copy(),
        ura_variance_m2=ura_var.copy(),
    )


def fit_half_interval_s(eph: GpsEphemeris) -> float:
    """How far from t_oe the ephemeris is used (s)."""
    return EXTENDED_FIT_HALF_INTERVAL_S if eph.fit_interval_flag else FIT_HALF_INTERVAL_S


class EphemerisStore:
    """The latest broadcast ephemeris of each PRN and IODE, and the selection for a time.

    :meth:`add` replaces an ephemeris of the same PRN and IODE (a re-broadcast or an
    upload reusing the IODE); at most :data:`MAX_EPHEMERIDES_PER_PRN` are kept per PRN
    (the oldest t_oe go first). Each ephemeris is packed once, on arrival.
    """

    def __init__(self, ephemerides: Iterable[GpsEphemeris] = ()) -> None:
        self._by_prn: dict[int, dict[int, tuple[GpsEphemeris, float, FloatArray]]] = {}
        self._latest_toe_gps_s: float | None = None
        for eph in ephemerides:
            self.add(eph)

    def __len__(self) -> int:
        return sum(len(v) for v in self._by_prn.values())

    @property
    def latest_toe_gps_s(self) -> float | None:
        """t_oe (GPS seconds) of the most recently added ephemeris: a full GPS time, which
        gives the week to measurement records that carry only a time of week."""
        return self._latest_toe_gps_s

    def add(self, eph: GpsEphemeris) -> None:
        """Keep ``eph`` (replacing the same PRN and IODE)."""
        entries = self._by_prn.setdefault(eph.prn, {})
        toe = toe_gps_s(eph)
        entries[eph.iode] = (eph, toe, pack(eph))
        if len(entries) > MAX_EPHEMERIDES_PER_PRN:
            oldest = min(entries, key=lambda iode: entries[iode][1])
            del entries[oldest]
        self._latest_toe_gps_s = toe

    def select(self, prn: int, t_gps_s: float) -> tuple[GpsEphemeris, FloatArray] | None:
        """The healthy ephemeris of ``prn`` with t_oe nearest to ``t_gps_s`` inside its fit
        interval (ties: the one added last), with its packed row; ``None`` if there is none."""
        entries = self._by_prn.get(prn)
        if not entries:
            return None
        best: tuple[GpsEphemeris, FloatArray] | None = None
        best_age = np.inf
        for eph, toe, row in entries.values():
            age = abs(t_gps_s - toe)
            if eph.health != 0 or age > fit_half_interval_s(eph):
                continue
            if age <= best_age:
                best, best_age = (eph, row), age
        return best
