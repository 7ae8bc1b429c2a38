"""GPS single-point positioning: weighted least squares on code pseudoranges, RAIM, Doppler.

:func:`solve` turns one :class:`~markovgps.core.gnss.types.ObservationEpoch` into an
:class:`SppSolution`, or raises :class:`~markovgps.core.errors.PositioningError`.

Measurement model (one row per satellite i, metres)::

    P_i = |r_i(t_i) - x| + w_e (X_i y - Y_i x) / c + b - c dts_i + I_i + T_i + noise

* ``t_i``, the transmit time: the receive time by the receiver clock minus the time of
  flight ``P_i / c`` is the transmit time by the satellite clock (exactly, whatever the
  receiver clock error); minus the satellite clock polynomial it is GPS time.
* ``r_i(t_i)`` from the broadcast ephemeris (:mod:`.ephemeris`) in the ECEF frame of
  ``t_i``; the earth's rotation during the flight (Sagnac) is the first-order term
  ``w_e (X_i y - Y_i x) / c``.
* ``dts_i``: the satellite clock with the relativistic term; for L1 C/A minus TGD
  (IS-GPS-200 20.3.3.3.3.2); the L1/L2 ionosphere-free combination
  ``(gamma P1 - P2) / (gamma - 1)`` (C1 taken for P1 when there is no P1) needs no
  TGD and no ionosphere model.
* ``I_i`` Klobuchar (:mod:`.atmosphere`), ``T_i`` Saastamoinen with a standard
  atmosphere and 70 % humidity; ``b`` the receiver clock bias (m).

The unknowns ``(x, y, z, b)`` are found by Gauss-Newton iterations of weighted least
squares, ``dx = (H' W H)^-1 H' W v``, until ``|dx| < 1e-4 m`` (at most 10 iterations),
from the previous solution or the earth's centre (where every satellite counts as
overhead and the atmosphere is left out for that first step). The covariance of the
solution is ``(H' W H)^-1``; DOPs come from the unweighted ``(G' G)^-1`` in east,
north, up and clock.

Weights (variance of row i, m^2), following RTKLIB 2.4.3 ``pntpos.c``:

    sigma_i^2 = eratio^2 (a^2 + b^2 / sin el) + URA_i^2 + 0.3^2
                + (0.5 I_i)^2 + (0.3 / (sin el + 0.1))^2

with RTKLIB's defaults ``eratio = 100``, ``a = b = 0.003 m`` (``varerr``: the code error
ratio times the phase error terms), the URA of the broadcast index (``var_uraeph``),
0.3 m of code bias (``ERR_CBIAS``), 50 % of the broadcast ionosphere (``ERR_BRDCI``),
0.3 m of Saastamoinen model error (``ERR_SAAS``); without ION parameters no ionosphere
is applied and 5 m is added instead (``ERR_ION``). The ionosphere-free option
multiplies the first term by 9, as ``varerr`` does, and has no ionosphere term.

Integrity (RAIM). The weighted sum of squared residuals is tested against the chi-square
quantile for ``n - 4`` degrees of freedom at ``false_alarm_probability`` (0.001 by
default: RTKLIB's ``chisqr`` table is the same quantile). When it fails, each satellite in
turn is left out; of the subsets with at least 5 satellites that pass the test (and the
GDOP limit, 30), the one with the smallest weighted sum of squares is the solution and
the satellite left out is reported in ``excluded_prns``; when none passes (or fewer than 6
satellites leave nothing to exclude): :class:`~markovgps.core.errors.IntegrityError`.
Where we differ from RTKLIB:
RTKLIB's RAIM (``raim_fde``) is off by default, so an epoch failing the test is not
solved there; ours excludes by default (``SppOptions.raim_exclusion``), and picks the
subset by its weighted rather than its unweighted residuals.

Velocity. With Doppler on four or more of the satellites used, the velocity and clock
drift solve ``-lambda_L1 D_i = e_i . (v_i - v) + w_e d/dt(X_i y - Y_i x) / c + d
- c ddts_i`` by weighted least squares, ``e_i`` the unit vector to the satellite,
``v_i`` and ``ddts_i`` its velocity and clock drift. The weights have the pseudorange
weights' shape, ``sigma_D^2 (1 + 1 / sin el)`` with ``doppler_sigma_mps`` (0.05 m/s);
RTKLIB's ``estvel`` is unweighted, and its Sagnac rate term has the opposite sign of the
derivative of its own range term (a few mm/s); ours is the derivative.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from markovgps.core.chi2 import chi2_quantile
from markovgps.core.errors import IntegrityError, PositioningError
from markovgps.core.frames import ecef_to_geodetic_scalar, enu_rotation

from .atmosphere import klobuchar_delay_m, saastamoinen_delay_m
from .constants import (
    EARTH_ROTATION_RAD_PER_S,
    GAMMA_L1_L2,
    L1_WAVELENGTH_M,
    SECONDS_PER_WEEK,
    SPEED_OF_LIGHT_MPS,
)
from .ephemeris import (
    EphemerisStore,
    FloatArray,
    SatelliteStates,
    clock_polynomial_s,
    satellite_states,
)
from .types import IonUtc, ObservationEpoch

Matrix3 = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]

MAX_GPS_PRN = 32
_OMEGA_OVER_C = EARTH_ROTATION_RAD_PER_S / SPEED_OF_LIGHT_MPS
BoolArray = NDArray[np.bool_]
_NEAR_CENTRE_M = 1.0e6  # below this distance from the centre there is no local horizon
_LOCAL_REUSE_M = 1.0  # elevations/atmosphere/weights are recomputed after a step this long


@dataclass(frozen=True, slots=True)
class SppOptions:
    """Settings of :func:`solve` (RTKLIB's defaults where RTKLIB has one; see the module)."""

    elevation_mask_deg: float = 15.0
    ionosphere_free: bool = False
    code_error_ratio: float = 100.0  # RTKLIB eratio: code error / phase error
    phase_error_m: float = 0.003  # RTKLIB err[1], a
    phase_error_elevation_m: float = 0.003  # RTKLIB err[2], b (divided by sin el)
    code_bias_sigma_m: float = 0.3
    ionosphere_model_error_ratio: float = 0.5
    no_ionosphere_sigma_m: float = 5.0
    troposphere_model_sigma_m: float = 0.3
    false_alarm_probability: float = 1e-3
    raim_exclusion: bool = True
    max_gdop: float = 30.0
    max_iterations: int = 10
    convergence_m: float = 1e-4
    doppler_sigma_mps: float = 0.05

    def __post_init__(self) -> None:
        if not 0.0 < self.false_alarm_probability < 1.0:
            raise PositioningError(
                f"false_alarm_probability must be in (0, 1), got {self.false_alarm_probability}"
            )
        if not -90.0 <= self.elevation_mask_deg < 90.0:
            raise PositioningError(f"elevation mask {self.elevation_mask_deg} deg is not an angle")


@dataclass(frozen=True, slots=True)
class SolutionDops:
    """Dilutions of precision of the satellites used (dimensionless)."""

    gdop: float
    pdop: float
    hdop: float
    vdop: float
    tdop: float


@dataclass(frozen=True, slots=True)
class UsedSatellite:
    """One satellite in the solution: direction seen from the antenna, residual, sigma."""

    prn: int
    azimuth_deg: float
    elevation_deg: float
    residual_m: float  # measured minus modelled pseudorange at the solution
    sigma_m: float  # the a-priori 1-sigma of its row
    snr_dbhz: float | None


@dataclass(frozen=True, slots=True)
class SppSolution:
    """A single-point solution.

    ``gps_week``/``receive_tow_s`` are the epoch's receive time by the receiver clock;
    ``gps_time_s`` (GPS seconds since 1980-01-06) is that time corrected by the
    estimated clock bias, the time the position belongs to. Covariances are 3x3 in m^2
    (ECEF x/y/z or local east/north/up at the solution); the velocity ones in (m/s)^2.
    ``chi2`` is the weighted sum of squared residuals, ``chi2_threshold`` its test limit
    (``None`` with 4 satellites: no redundancy, no test).
    """

    gps_week: int
    receive_tow_s: float
    gps_time_s: float
    position_ecef_m: tuple[float, float, float]
    lat_deg: float
    lon_deg: float
    alt_hae_m: float
    clock_bias_m: float
    position_cov_ecef_m2: Matrix3
    position_cov_enu_m2: Matrix3
    clock_variance_m2: float
    dops: SolutionDops
    satellites: tuple[UsedSatellite, ...]
    excluded_prns: tuple[int, ...]
    chi2: float
    chi2_threshold: float | None
    iterations: int
    velocity_ecef_mps: tuple[float, float, float] | None = None
    velocity_enu_mps: tuple[float, float, float] | None = None
    velocity_cov_enu_m2_per_s2: Matrix3 | None = None
    clock_drift_mps: float | None = None

    @property
    def used_prns(self) -> tuple[int, ...]:
        """PRNs of the satellites in the solution."""
        return tuple(s.prn for s in self.satellites)


@dataclass(frozen=True, slots=True, eq=False)
class _Rows:
    """The satellites that have a range and an ephemeris, before the elevation mask."""

    prns: tuple[int, ...]
    range_m: FloatArray
    doppler_hz: FloatArray  # nan where not measured
    snr_dbhz: tuple[float | None, ...]
    states: SatelliteStates
    clock_m: FloatArray  # c * (satellite clock, minus TGD for L1)


@dataclass(frozen=True, slots=True, eq=False)
class _Fit:
    x: FloatArray  # (4,) position m and clock bias m
    cov: FloatArray  # (4, 4)
    used: BoolArray
    residual_m: FloatArray  # over all rows (0 where unused)
    sigma_m: FloatArray
    az_rad: FloatArray
    el_rad: FloatArray
    los: FloatArray  # (n, 3) unit vectors receiver -> satellite
    chi2: float
    iterations: int


def solve(
    epoch: ObservationEpoch,
    ephemerides: EphemerisStore,
    ion: IonUtc | None,
    options: SppOptions = SppOptions(),
    initial_ecef_m: tuple[float, float, float] | None = None,
) -> SppSolution:
    """The single-point solution of ``epoch`` (see the module for the model)."""
    if epoch.gps_week is None:
        raise PositioningError(
            "the GPS week of the measurements is unknown (no ephemeris, date or configured week)"
        )
    t_rx = epoch.gps_week * SECONDS_PER_WEEK + epoch.receive_tow_s
    rows = _rows(epoch, ephemerides, t_rx, options)
    if len(rows.prns) < 4:
        raise PositioningError(
            f"{len(rows.prns)} satellites with a range and an ephemeris; 4 are needed"
        )
    x0 = np.zeros(4) if initial_ecef_m is None else np.array([*initial_ecef_m, 0.0])
    all_rows = np.ones(len(rows.prns), dtype=bool)
    fit = _fit(rows, all_rows, x0, ion, epoch.receive_tow_s, options)
    excluded: tuple[int, ...] = ()
    threshold = _threshold(fit, options)
    if threshold is not None and fit.chi2 > threshold:
        fit, excluded, threshold = _exclude_one(rows, fit, threshold, ion, epoch, options)
    dops = _dops(fit)
    if dops.gdop > options.max_gdop:
        raise PositioningError(f"GDOP {dops.gdop:.1f} above {options.max_gdop}")
    return _solution(epoch, t_rx, rows, fit, dops, excluded, threshold, options)


def _rows(
    epoch: ObservationEpoch, store: EphemerisStore, t_rx: float, options: SppOptions
) -> _Rows:
    prns: list[int] = []
    ranges: list[float] = []
    dopplers: list[float] = []
    snrs: list[float | None] = []
    packed: list[FloatArray] = []
    seen: set[int] = set()
    for sat in epoch.satellites:
        if not 1 <= sat.prn <= MAX_GPS_PRN or sat.prn in seen:
            continue
        l1 = sat.c1_m if sat.c1_m is not None else sat.p1_m
        if options.ionosphere_free:
            if l1 is None or sat.p2_m is None:
                continue
            pr = (GAMMA_L1_L2 * l1 - sat.p2_m) / (GAMMA_L1_L2 - 1.0)
        else:
            if l1 is None:
                continue
            pr = l1
        if not math.isfinite(pr) or pr <= 0.0:
            continue
        chosen = store.select(sat.prn, t_rx)
        if chosen is None:
            continue
        seen.add(sat.prn)
        prns.append(sat.prn)
        ranges.append(pr)
        dopplers.append(sat.d1_hz if sat.d1_hz is not None else math.nan)
        snrs.append(sat.snr1_dbhz)
        packed.append(chosen[1])
    if not prns:
        return _Rows((), np.zeros(0), np.zeros(0), (), _empty_states(), np.zeros(0))
    range_m = np.array(ranges)
    table = np.vstack(packed)
    t_sv = t_rx - range_m / SPEED_OF_LIGHT_MPS
    t_tx = t_sv - clock_polynomial_s(table, t_sv)
    states = satellite_states(prns, table, t_tx)
    clock_s = states.clock_bias_s if options.ionosphere_free else states.clock_bias_s - states.tgd_s
    return _Rows(
        tuple(prns), range_m, np.array(dopplers), tuple(snrs), states, SPEED_OF_LIGHT_MPS * clock_s
    )


def _empty_states() -> SatelliteStates:
    z = np.zeros(0)
    return SatelliteStates((), np.zeros((0, 3)), np.zeros((0, 3)), z, z, z, z)


def _fit(
    rows: _Rows,
    selected: BoolArray,
    x0: FloatArray,
    ion: IonUtc | None,
    tow_s: float,
    options: SppOptions,
) -> _Fit:
    """Gauss-Newton WLS over the ``selected`` rows (the elevation mask applied each step)."""
    sat = rows.states.position_ecef_m
    x = x0.astype(np.float64, copy=True)
    mask_rad = math.radians(options.elevation_mask_deg)
    n = len(rows.prns)
    design = np.ones((n, 4))
    local_at: FloatArray | None = None
    for iteration in range(1, options.max_iterations + 1):
        d = sat - x[:3]
        dist = np.sqrt(np.einsum("ij,ij->i", d, d))
        los = d / dist[:, None]
        sagnac = _OMEGA_OVER_C * (sat[:, 0] * x[1] - sat[:, 1] * x[0])
        if local_at is None or float(np.linalg.norm(x[:3] - local_at)) > _LOCAL_REUSE_M:
            # directions, atmosphere and weights change by < 1e-6 relative per metre moved
            local_at = x[:3].copy()
            az, el, delay, var_atm = _local(x, los, ion, tow_s, options)
            centre = float(np.linalg.norm(x[:3])) <= _NEAR_CENTRE_M
            used = selected if centre else selected & (el >= mask_rad)
            count = int(used.sum())
            if count < 4:
                raise PositioningError(
                    f"{count} satellites above the {options.elevation_mask_deg:g} deg "
                    "mask; 4 are needed"
                )
            sigma = np.sqrt(_variance(np.sin(el), rows.states.ura_variance_m2, var_atm, options))
            weight = 1.0 / sigma[used]
        residual = rows.range_m - (dist + sagnac + x[3] - rows.clock_m + delay)
        design[:, :3] = -los
        H = design[used] * weight[:, None]
        v = residual[used] * weight
        try:
            cov = np.asarray(np.linalg.inv(H.T @ H), dtype=np.float64)
        except np.linalg.LinAlgError as exc:
            raise PositioningError(f"singular geometry: {exc}") from exc
        dx = cov @ (H.T @ v)
        x = x + dx
        if float(np.linalg.norm(dx)) < options.convergence_m:
            # residuals at the converged point (the last step moved it < 0.1 mm)
            res = np.where(used, residual - design @ dx, 0.0)
            chi2 = float(np.sum((res[used] / sigma[used]) ** 2))
            return _Fit(x, cov, used, res, sigma, az, el, los, chi2, iteration)
    raise PositioningError(f"no convergence in {options.max_iterations} iterations")


def _local(
    x: FloatArray, los: FloatArray, ion: IonUtc | None, tow_s: float, options: SppOptions
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Azimuth, elevation (rad), atmospheric delay (m) and its variance (m^2) per row."""
    n = los.shape[0]
    if float(np.linalg.norm(x[:3])) <= _NEAR_CENTRE_M:
        half_pi = np.full(n, math.pi / 2.0)
        return np.zeros(n), half_pi, np.zeros(n), np.zeros(n)
    lat_deg, lon_deg, h_m = ecef_to_geodetic_scalar(float(x[0]), float(x[1]), float(x[2]))
    enu = los @ enu_rotation(lat_deg, lon_deg).T
    az = np.mod(np.arctan2(enu[:, 0], enu[:, 1]), 2.0 * math.pi)
    el = np.arcsin(np.clip(enu[:, 2], -1.0, 1.0))
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    trop = saastamoinen_delay_m(lat, h_m, el)
    var = (options.troposphere_model_sigma_m / (np.sin(el) + 0.1)) ** 2
    if options.ionosphere_free:
        return az, el, trop, var
    if ion is None:
        return az, el, trop, var + options.no_ionosphere_sigma_m**2
    iono = klobuchar_delay_m(ion, lat, lon, az, el, tow_s)
    var = var + (options.ionosphere_model_error_ratio * iono) ** 2
    return az, el, trop + iono, var


def _variance(
    sin_el: FloatArray, ura_var: FloatArray, var_atm: FloatArray, options: SppOptions
) -> FloatArray:
    """RTKLIB's ``varerr`` + URA + code bias + atmosphere (m^2); see the module."""
    safe = np.maximum(sin_el, 1e-3)
    code = options.code_error_ratio**2 * (
        options.phase_error_m**2 + options.phase_error_elevation_m**2 / safe
    )
    if options.ionosphere_free:
        code = code * 9.0
    return np.asarray(code + ura_var + options.code_bias_sigma_m**2 + var_atm, dtype=np.float64)


def _threshold(fit: _Fit, options: SppOptions) -> float | None:
    dof = int(fit.used.sum()) - 4
    if dof < 1:
        return None
    return chi2_quantile(1.0 - options.false_alarm_probability, dof)


def _exclude_one(
    rows: _Rows,
    fit: _Fit,
    threshold: float,
    ion: IonUtc | None,
    epoch: ObservationEpoch,
    options: SppOptions,
) -> tuple[_Fit, tuple[int, ...], float | None]:
    """The best fit without one satellite that passes the test (RAIM's exclusion)."""
    used_idx = np.flatnonzero(fit.used)
    failed = (
        f"residual test failed: chi2 {fit.chi2:.1f} > {threshold:.1f} "
        f"with {used_idx.size} satellites"
    )
    if not options.raim_exclusion or used_idx.size < 6:
        raise IntegrityError(failed + ("" if options.raim_exclusion else "; exclusion is off"))
    best: tuple[_Fit, int, float] | None = None
    for i in used_idx:
        keep = fit.used.copy()
        keep[i] = False
        try:
            trial = _fit(rows, keep, fit.x, ion, epoch.receive_tow_s, options)
        except PositioningError:
            continue
        limit = _threshold(trial, options)
        if int(trial.used.sum()) < 5 or limit is None or trial.chi2 > limit:
            continue
        if _dops(trial).gdop > options.max_gdop:
            continue
        if best is None or trial.chi2 < best[0].chi2:
            best = (trial, int(i), limit)
    if best is None:
        raise IntegrityError(failed + "; no single satellite's exclusion passes it")
    return best[0], (rows.prns[best[1]],), best[2]


def _dops(fit: _Fit) -> SolutionDops:
    """DOPs from the unweighted geometry in east/north/up/clock at the solution."""
    el, az = fit.el_rad[fit.used], fit.az_rad[fit.used]
    ce = np.cos(el)
    G = np.column_stack((ce * np.sin(az), ce * np.cos(az), np.sin(el), np.ones(el.size)))
    try:
        Q = np.linalg.inv(G.T @ G)
    except np.linalg.LinAlgError as exc:
        raise PositioningError(f"singular geometry: {exc}") from exc
    d = np.diag(Q)
    return SolutionDops(
        gdop=float(np.sqrt(np.sum(d))),
        pdop=float(np.sqrt(d[0] + d[1] + d[2])),
        hdop=float(np.sqrt(d[0] + d[1])),
        vdop=float(np.sqrt(d[2])),
        tdop=float(np.sqrt(d[3])),
    )


def _matrix3(m: FloatArray) -> Matrix3:
    r = [tuple(float(v) for v in m[i, :3]) for i in range(3)]
    return ((r[0][0], r[0][1], r[0][2]), (r[1][0], r[1][1], r[1][2]), (r[2][0], r[2][1], r[2][2]))


def _solution(
    epoch: ObservationEpoch,
    t_rx: float,
    rows: _Rows,
    fit: _Fit,
    dops: SolutionDops,
    excluded: tuple[int, ...],
    threshold: float | None,
    options: SppOptions,
) -> SppSolution:
    assert epoch.gps_week is not None
    x = fit.x
    lat_deg, lon_deg, alt_m = ecef_to_geodetic_scalar(float(x[0]), float(x[1]), float(x[2]))
    rot = enu_rotation(lat_deg, lon_deg)
    cov_ecef = fit.cov[:3, :3]
    satellites = tuple(
        UsedSatellite(
            prn=rows.prns[i],
            azimuth_deg=math.degrees(float(fit.az_rad[i])),
            elevation_deg=math.degrees(float(fit.el_rad[i])),
            residual_m=float(fit.residual_m[i]),
            sigma_m=float(fit.sigma_m[i]),
            snr_dbhz=rows.snr_dbhz[i],
        )
        for i in np.flatnonzero(fit.used)
    )
    vel = _velocity(rows, fit, rot, options)
    return SppSolution(
        gps_week=epoch.gps_week,
        receive_tow_s=epoch.receive_tow_s,
        gps_time_s=t_rx - float(x[3]) / SPEED_OF_LIGHT_MPS,
        position_ecef_m=(float(x[0]), float(x[1]), float(x[2])),
        lat_deg=lat_deg,
        lon_deg=lon_deg,
        alt_hae_m=alt_m,
        clock_bias_m=float(x[3]),
        position_cov_ecef_m2=_matrix3(cov_ecef),
        position_cov_enu_m2=_matrix3(rot @ cov_ecef @ rot.T),
        clock_variance_m2=float(fit.cov[3, 3]),
        dops=dops,
        satellites=satellites,
        excluded_prns=excluded,
        chi2=fit.chi2,
        chi2_threshold=threshold,
        iterations=fit.iterations,
        velocity_ecef_mps=None if vel is None else vel[0],
        velocity_enu_mps=None if vel is None else vel[1],
        velocity_cov_enu_m2_per_s2=None if vel is None else vel[2],
        clock_drift_mps=None if vel is None else vel[3],
    )


_Velocity = tuple[tuple[float, float, float], tuple[float, float, float], Matrix3, float]


def _velocity(rows: _Rows, fit: _Fit, rot: FloatArray, options: SppOptions) -> _Velocity | None:
    """(ECEF velocity, ENU velocity, its ENU covariance, clock drift m/s) from the Dopplers
    (see the module), or ``None`` with fewer than 4 of the satellites used measured."""
    use = fit.used & np.isfinite(rows.doppler_hz)
    if int(use.sum()) < 4:
        return None
    pos = fit.x[:3]
    sat = rows.states.position_ecef_m[use]
    sat_vel = rows.states.velocity_ecef_mps[use]
    los = fit.los[use]
    observed = -L1_WAVELENGTH_M * rows.doppler_hz[use]
    drift_m = SPEED_OF_LIGHT_MPS * rows.states.clock_drift_s_per_s[use]
    # range rate = los.(v_sat - v) + w/c (VX_s y + X_s vy - VY_s x - Y_s vx) + d - c ddts
    known = (
        np.einsum("ij,ij->i", los, sat_vel)
        + _OMEGA_OVER_C * (sat_vel[:, 0] * pos[1] - sat_vel[:, 1] * pos[0])
        - drift_m
    )
    d_v = np.column_stack(
        (
            -los[:, 0] - _OMEGA_OVER_C * sat[:, 1],
            -los[:, 1] + _OMEGA_OVER_C * sat[:, 0],
            -los[:, 2],
            np.ones(los.shape[0]),
        )
    )
    sin_el = np.maximum(np.sin(fit.el_rad[use]), 1e-3)
    sigma = options.doppler_sigma_mps * np.sqrt(1.0 + 1.0 / sin_el)
    H = d_v / sigma[:, None]
    try:
        cov = np.linalg.inv(H.T @ H)
    except np.linalg.LinAlgError:
        return None
    est = cov @ (H.T @ ((observed - known) / sigma))
    vel_ecef = est[:3]
    vel_enu = rot @ vel_ecef
    return (
        (float(vel_ecef[0]), float(vel_ecef[1]), float(vel_ecef[2])),
        (float(vel_enu[0]), float(vel_enu[1]), float(vel_enu[2])),
        _matrix3(rot @ cov[:3, :3] @ rot.T),
        float(est[3]),
    )
