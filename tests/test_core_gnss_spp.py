"""Single-point positioning on synthetic measurements with a known truth.

Satellites fly broadcast orbits (eight made-up circular-ish ephemerides in three planes);
the pseudoranges are built here from the truth by solving the light-time equation
directly (iterating the transmit time until the geometric range is consistent to 1 um,
with the earth's rotation during the flight applied as a rotation of the satellite
position, not as the solver's first-order Sagnac term), plus the satellite clock, the
receiver clock and the troposphere. Dopplers come from the numerical derivative of the
same ranges along the receiver's true motion. The solver has to recover the truth.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from markovgps.core.errors import PositioningError
from markovgps.core.frames import enu_rotation, geodetic_to_ecef_scalar
from markovgps.core.gnss.atmosphere import saastamoinen_delay_m
from markovgps.core.gnss.constants import (
    EARTH_ROTATION_RAD_PER_S,
    GAMMA_L1_L2,
    L1_WAVELENGTH_M,
    SECONDS_PER_WEEK,
    SPEED_OF_LIGHT_MPS,
)
from markovgps.core.gnss.ephemeris import EphemerisStore, pack, satellite_states
from markovgps.core.gnss.spp import SppOptions, solve
from markovgps.core.gnss.types import GpsEphemeris, ObservationEpoch, SatelliteObservation

WEEK = 1800
TOW_S = 36_100.0
LAT, LON, H = 33.1567, -117.0649, 260.0
CLOCK_M = 12_345.6
DRIFT_MPS = 0.75
SIGMA_M = 1.0  # pseudorange noise for the noisy cases


def _ephemerides() -> list[GpsEphemeris]:
    out = []
    for k in range(24):  # six planes of four, as the GPS constellation
        plane, slot = divmod(k, 4)
        out.append(
            GpsEphemeris(
                prn=k + 1, week=WEEK, iodc=k, iode=k, tow_s=30_000, toc_s=36_000,
                toe_s=36_000, tgd_s=-5e-9, af2_s_per_s2=0.0, af1_s_per_s=1e-12 * (k % 5),
                af0_s=1e-5 * (k % 7 - 3), crs_m=0.0, delta_n_rad_per_s=0.0,
                m0_rad=slot * math.pi / 2 + plane * 0.5, cuc_rad=0.0, eccentricity=0.01,
                cus_rad=0.0, sqrt_a_sqrt_m=5153.7, cic_rad=0.0,
                omega0_rad=-math.pi + plane * math.pi / 3, cis_rad=0.0, i0_rad=0.96, crc_m=0.0,
                omega_rad=0.3, omega_dot_rad_per_s=-8e-9, idot_rad_per_s=0.0, flags=0,
            )
        )  # fmt: skip
    return out


def _truth(t_offset_s: float = 0.0, vel_enu: tuple[float, float, float] = (0, 0, 0)):
    x0 = np.array(geodetic_to_ecef_scalar(LAT, LON, H))
    v = enu_rotation(LAT, LON).T @ np.array(vel_enu, dtype=float)
    return x0 + v * t_offset_s, v


def _range_m(eph: GpsEphemeris, rx_ecef: np.ndarray, t_rx_gps: float) -> tuple[float, float]:
    """(geometric range with earth rotation, satellite clock incl. relativity) by iterating
    the light-time equation."""
    row = pack(eph)[None, :]
    tau = 0.07
    for _ in range(20):
        st = satellite_states([eph.prn], row, np.array([t_rx_gps - tau]))
        angle = EARTH_ROTATION_RAD_PER_S * tau
        c, s = math.cos(angle), math.sin(angle)
        sat = st.position_ecef_m[0]
        rotated = np.array([c * sat[0] + s * sat[1], -s * sat[0] + c * sat[1], sat[2]])
        rho = float(np.linalg.norm(rotated - rx_ecef))
        new_tau = rho / SPEED_OF_LIGHT_MPS
        if abs(new_tau - tau) * SPEED_OF_LIGHT_MPS < 1e-6:
            break
        tau = new_tau
    return rho, float(st.clock_bias_s[0])


def _elevation(eph: GpsEphemeris, rx_ecef: np.ndarray, t: float) -> float:
    st = satellite_states([eph.prn], pack(eph)[None, :], np.array([t]))
    d = st.position_ecef_m[0] - rx_ecef
    enu = enu_rotation(LAT, LON) @ (d / np.linalg.norm(d))
    return math.asin(enu[2])


def _epoch(
    noise_m: np.ndarray | None = None,
    bias: dict[int, float] | None = None,
    vel_enu: tuple[float, float, float] = (0.0, 0.0, 0.0),
    dual: bool = False,
    iono_l1_m: float = 0.0,
) -> ObservationEpoch:
    ephs = _ephemerides()
    t_true = WEEK * SECONDS_PER_WEEK + TOW_S - CLOCK_M / SPEED_OF_LIGHT_MPS
    rx, _ = _truth()
    sats = []
    for k, eph in enumerate(ephs):
        el = _elevation(eph, rx, t_true)
        if el < math.radians(5):
            continue
        rho, dts = _range_m(eph, rx, t_true)
        trop = float(saastamoinen_delay_m(math.radians(LAT), H, np.array([el]))[0])
        common = rho + CLOCK_M + trop + (0.0 if bias is None else bias.get(eph.prn, 0.0))
        if noise_m is not None:
            common += float(noise_m[k])
        iono = iono_l1_m / math.sin(el + 0.2)  # any elevation-dependent delay
        c1 = common - SPEED_OF_LIGHT_MPS * (dts - eph.tgd_s) + iono
        p2 = common - SPEED_OF_LIGHT_MPS * (dts - GAMMA_L1_L2 * eph.tgd_s) + GAMMA_L1_L2 * iono
        # Doppler: -d(range)/dt / lambda along the true motion, by central difference
        h = 0.05
        ahead, _ = _range_m(eph, _truth(h, vel_enu)[0], t_true + h)
        behind, _ = _range_m(eph, _truth(-h, vel_enu)[0], t_true - h)
        drift_sv = float(
            satellite_states([eph.prn], pack(eph)[None, :], np.array([t_true])).clock_drift_s_per_s[
                0
            ]
        )
        rate = (ahead - behind) / (2 * h) + DRIFT_MPS - SPEED_OF_LIGHT_MPS * drift_sv
        sats.append(
            SatelliteObservation(
                prn=eph.prn, c1_m=c1, p2_m=p2 if dual else None, d1_hz=-rate / L1_WAVELENGTH_M
            )
        )
    return ObservationEpoch(WEEK, TOW_S, tuple(sats))


def _enu_error(sol) -> np.ndarray:  # type: ignore[no-untyped-def]
    rx, _ = _truth()
    return enu_rotation(LAT, LON) @ (np.array(sol.position_ecef_m) - rx)


STORE = EphemerisStore(_ephemerides())


def test_noise_free_solution_recovers_the_truth() -> None:
    epoch = _epoch()
    assert len(epoch.satellites) >= 6
    sol = solve(epoch, STORE, None, SppOptions(elevation_mask_deg=5.0))
    # residual model error: first-order Sagnac vs the exact rotation (< 1 mm here)
    assert np.linalg.norm(_enu_error(sol)) < 5e-3
    assert sol.clock_bias_m == pytest.approx(CLOCK_M, abs=5e-3)
    assert sol.gps_time_s == pytest.approx(
        WEEK * SECONDS_PER_WEEK + TOW_S - CLOCK_M / SPEED_OF_LIGHT_MPS, abs=1e-9
    )
    assert sol.excluded_prns == ()
    assert all(abs(s.residual_m) < 5e-3 for s in sol.satellites)


def test_dops_are_the_geometry() -> None:
    sol = solve(_epoch(), STORE, None, SppOptions(elevation_mask_deg=5.0))
    G = np.array(
        [
            [
                math.cos(math.radians(s.elevation_deg)) * math.sin(math.radians(s.azimuth_deg)),
                math.cos(math.radians(s.elevation_deg)) * math.cos(math.radians(s.azimuth_deg)),
                math.sin(math.radians(s.elevation_deg)),
                1.0,
            ]
            for s in sol.satellites
        ]
    )
    Q = np.linalg.inv(G.T @ G)
    assert sol.dops.hdop == pytest.approx(math.sqrt(Q[0, 0] + Q[1, 1]), rel=1e-9)
    assert sol.dops.vdop == pytest.approx(math.sqrt(Q[2, 2]), rel=1e-9)
    assert sol.dops.gdop == pytest.approx(math.sqrt(np.trace(Q)), rel=1e-9)


def test_elevation_mask_drops_low_satellites() -> None:
    epoch = _epoch()
    low = solve(epoch, STORE, None, SppOptions(elevation_mask_deg=5.0))
    high = solve(epoch, STORE, None, SppOptions(elevation_mask_deg=30.0))
    assert all(s.elevation_deg >= 30.0 for s in high.satellites)
    assert len(high.satellites) < len(low.satellites)


def test_covariance_matches_the_scatter() -> None:
    """With noise of the model's own sigma per row, the errors' normalised squares (NEES)
    average 3 (the position's dimension); 300 seeded trials put the mean within
    3 sqrt(2 * 3 / 300) = 0.42 of it."""
    rng = np.random.default_rng(7)
    epoch0 = _epoch()
    base = solve(epoch0, STORE, None, SppOptions(elevation_mask_deg=5.0, raim_exclusion=False))
    sigmas = {s.prn: s.sigma_m for s in base.satellites}
    ephs = _ephemerides()
    nees = []
    for _ in range(300):
        noise = {e.prn: sigmas.get(e.prn, 0.0) * rng.standard_normal() for e in ephs}
        noisy = ObservationEpoch(
            WEEK,
            TOW_S,
            tuple(
                dataclasses.replace(s, c1_m=(s.c1_m or 0.0) + noise[s.prn])
                for s in epoch0.satellites
            ),
        )
        opts = SppOptions(
            elevation_mask_deg=5.0, raim_exclusion=False, false_alarm_probability=1e-9
        )
        sol = solve(noisy, STORE, None, opts, initial_ecef_m=base.position_ecef_m)
        err = _enu_error(sol)
        cov = np.array(sol.position_cov_enu_m2)
        nees.append(float(err @ np.linalg.solve(cov, err)))
    assert abs(np.mean(nees) - 3.0) < 0.42


def test_raim_excludes_a_satellite_with_a_100_m_bias() -> None:
    rng = np.random.default_rng(3)
    noise = 0.3 * rng.standard_normal(24)
    visible = [s.prn for s in _epoch().satellites]
    bad = visible[len(visible) // 2]
    epoch = _epoch(noise_m=noise, bias={bad: 100.0})
    sol = solve(epoch, STORE, None, SppOptions(elevation_mask_deg=5.0))
    assert sol.excluded_prns == (bad,)
    assert bad not in sol.used_prns
    assert sol.chi2_threshold is not None and sol.chi2 <= sol.chi2_threshold
    assert np.linalg.norm(_enu_error(sol)) < 10 * np.sqrt(np.trace(sol.position_cov_enu_m2))
    with pytest.raises(PositioningError, match="residual test"):
        solve(epoch, STORE, None, SppOptions(elevation_mask_deg=5.0, raim_exclusion=False))


def test_doppler_gives_velocity_and_drift() -> None:
    vel = (3.0, -4.0, 0.5)
    sol = solve(_epoch(vel_enu=vel), STORE, None, SppOptions(elevation_mask_deg=5.0))
    assert sol.velocity_enu_mps is not None and sol.clock_drift_mps is not None
    # The truth is the exact range rate (central difference over +-0.05 s: ~1e-6 m/s); the
    # solver's model is first order in v/c: it neglects the change of the transmit time
    # with the receive time, a factor (1 - range rate / c) on the satellite velocity,
    # <= 800 m/s * 3.9 km/s / c = 1 cm/s per satellite.
    np.testing.assert_allclose(sol.velocity_enu_mps, vel, atol=1e-2)
    assert sol.clock_drift_mps == pytest.approx(DRIFT_MPS, abs=1e-2)
    assert sol.velocity_cov_enu_m2_per_s2 is not None


def test_ionosphere_free_removes_an_unmodelled_ionosphere() -> None:
    epoch = _epoch(dual=True, iono_l1_m=7.0)
    single = solve(epoch, STORE, None, SppOptions(elevation_mask_deg=5.0))
    dual = solve(epoch, STORE, None, SppOptions(elevation_mask_deg=5.0, ionosphere_free=True))
    assert np.linalg.norm(_enu_error(dual)) < 5e-3
    assert np.linalg.norm(_enu_error(single)) > 1.0  # unmodelled: metres of error


def test_unsolvable_epochs_raise_positioning_errors() -> None:
    epoch = _epoch()
    with pytest.raises(PositioningError, match="GPS week"):
        solve(dataclasses.replace(epoch, gps_week=None), STORE, None)
    with pytest.raises(PositioningError, match="4 are needed"):
        solve(dataclasses.replace(epoch, satellites=epoch.satellites[:3]), STORE, None)
    with pytest.raises(PositioningError, match="4 are needed"):
        solve(epoch, EphemerisStore(), None)
