"""Broadcast ephemeris -> satellite position and clock, checked against RTKLIB.

The independent reference is RTKLIB's own satellite positions: ``rnx2rtkp -x 4`` traces,
for every satellite of every epoch, the transmit time (GPST, to 1 us), the ECEF position
(to 1 mm) and the clock bias with the relativistic term (ns, to 1 ps) that its
``eph2pos`` computed from convbin's RINEX navigation file of the same RT17 recording. We
evaluate our :func:`satellite_states` at the same times from the ephemerides our decoder
reads from the RT17 file. Tolerances from the printed precision: 0.5 us of transmit time is
2 mm of satellite motion (3.9 km/s), plus 0.5 mm of print rounding -> 5 mm; the clock's
print is 0.5 ps, its drift over 0.5 us nothing -> 2 ps.
"""

from __future__ import annotations

import calendar
import dataclasses
import math
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest
from conftest import require_program
from rt17_data import rt17_file

from markovgps.core.gnss.constants import SECONDS_PER_WEEK
from markovgps.core.gnss.ephemeris import (
    EphemerisStore,
    pack,
    satellite_states,
    toe_gps_s,
)
from markovgps.core.gnss.types import GpsEphemeris
from markovgps.drivers.decoder import StreamDecoder
from markovgps.drivers.gpstime import GPS_EPOCH_UNIX_S

_TRACE = re.compile(
    r"^4 (\d{4})/(\d\d)/(\d\d) (\d\d):(\d\d):(\d\d\.\d+) sat=\s*(\d+) "
    r"rs=\s*(\S+)\s+(\S+)\s+(\S+) dts=\s*(\S+)"
)


def _ephemerides(path: Path) -> list[GpsEphemeris]:
    decoder = StreamDecoder(str(path), spp="off")
    return [r for r in decoder.feed(path.read_bytes()) if isinstance(r, GpsEphemeris)]


def _rtklib_satellites(tmp_path: Path, rt17: Path) -> list[tuple[int, float, np.ndarray, float]]:
    convbin = require_program("convbin")
    rnx2rtkp = require_program("rnx2rtkp")
    obs, nav, pos = tmp_path / "x.obs", tmp_path / "x.nav", tmp_path / "x.pos"
    subprocess.run(
        [convbin, "-r", "rt17", "-tr", "2014/07/06", "00:00:00", str(rt17), "-o", str(obs),
         "-n", str(nav)],
        check=True, capture_output=True, timeout=60,
    )  # fmt: skip
    subprocess.run(
        [rnx2rtkp, "-p", "0", "-x", "4", "-o", str(pos), str(obs), str(nav)],
        check=True, capture_output=True, timeout=60,
    )  # fmt: skip
    rows = []
    for line in (tmp_path / "x.pos.trace").read_text().splitlines():
        m = _TRACE.match(line)
        if m is None:
            continue
        y, mo, d, hh, mm = (int(m.group(i)) for i in range(1, 6))
        t_gps = calendar.timegm((y, mo, d, hh, mm, 0)) + float(m.group(6)) - GPS_EPOCH_UNIX_S
        xyz = np.array([float(m.group(i)) for i in (8, 9, 10)])
        rows.append((int(m.group(7)), t_gps, xyz, float(m.group(11)) * 1e-9))
    return rows


def test_positions_and_clocks_match_rtklib_eph2pos(tmp_path: Path) -> None:
    rt17 = rt17_file("rt17e_20140706.rt17")
    store = EphemerisStore(_ephemerides(rt17))
    rows = _rtklib_satellites(tmp_path, rt17)
    assert len(rows) > 400  # 88 epochs x 6-7 satellites
    worst_m = worst_s = 0.0
    for prn, t_gps, xyz, dts in rows:
        chosen = store.select(prn, t_gps)
        assert chosen is not None, (prn, t_gps)
        states = satellite_states([prn], chosen[1][None, :], np.array([t_gps]))
        worst_m = max(worst_m, float(np.linalg.norm(states.position_ecef_m[0] - xyz)))
        worst_s = max(worst_s, abs(float(states.clock_bias_s[0]) - dts))
    assert worst_m < 5e-3
    assert worst_s < 2e-12


def _sample() -> GpsEphemeris:
    # PRN 14 of rt17e_20140706 (week 1800, t_oe 36000 s), as the decoder reads it
    return GpsEphemeris(
        prn=14, week=1800, iodc=58, iode=58, tow_s=28818, toc_s=36000, toe_s=36000,
        tgd_s=-9.313225746154785e-09, af2_s_per_s2=0.0, af1_s_per_s=-3.524291969370097e-12,
        af0_s=1.570302993059158e-04, crs_m=65.25, delta_n_rad_per_s=4.525545650004e-09,
        m0_rad=-2.76621086612, cuc_rad=3.42540442944e-06, eccentricity=7.70047318656e-03,
        cus_rad=5.73322176933e-06, sqrt_a_sqrt_m=5153.68374062, cic_rad=2.08616256714e-07,
        omega0_rad=-0.28115784237, cis_rad=-4.84287738800e-08, i0_rad=0.969977276041,
        crc_m=272.15625, omega_rad=-1.99740071327, omega_dot_rad_per_s=-8.04319217410e-09,
        idot_rad_per_s=9.39324840936e-11, flags=0,
    )  # fmt: skip


def test_velocity_and_drift_are_the_derivatives() -> None:
    eph = _sample()
    row = pack(eph)[None, :]
    t = toe_gps_s(eph) + 1234.5
    h = 0.5
    mid = satellite_states([14], row, np.array([t]))
    lo = satellite_states([14], row, np.array([t - h]))
    hi = satellite_states([14], row, np.array([t + h]))
    numeric = (hi.position_ecef_m[0] - lo.position_ecef_m[0]) / (2 * h)
    # central difference error ~ h^2/6 |jerk| (< 1e-3 m/s^3 for a GPS orbit): < 1e-4 m/s
    np.testing.assert_allclose(mid.velocity_ecef_mps[0], numeric, atol=1e-4)
    # a GPS satellite moves at 3.9 km/s inertially, 1.3-3.9 km/s in the rotating frame
    assert 1000 < np.linalg.norm(mid.velocity_ecef_mps[0]) < 4000
    drift = (hi.clock_bias_s[0] - lo.clock_bias_s[0]) / (2 * h)
    assert mid.clock_drift_s_per_s[0] == pytest.approx(drift, abs=1e-15)


def test_week_crossover_is_the_same_instant() -> None:
    """An ephemeris whose t_oe is early in the next week, broadcast at the end of this week,
    evaluated at the end of this week: t_k is negative and small, as IS-GPS-200 says."""
    base = _sample()
    late = dataclasses.replace(base, week=1800, tow_s=600_000, toe_s=1_200, toc_s=1_200)
    same = dataclasses.replace(late, week=1801, tow_s=600_000 - SECONDS_PER_WEEK)
    assert toe_gps_s(late) == 1801 * SECONDS_PER_WEEK + 1_200
    assert toe_gps_s(same) == toe_gps_s(late)
    t = np.array([1800 * SECONDS_PER_WEEK + 604_000.0])
    a = satellite_states([14], pack(late)[None, :], t)
    b = satellite_states([14], pack(same)[None, :], t)
    np.testing.assert_array_equal(a.position_ecef_m, b.position_ecef_m)
    # the orbit radius stays a GPS one (a wrong week would put t_k a week away)
    assert 2.5e7 < np.linalg.norm(a.position_ecef_m[0]) < 2.7e7


def test_selection_nearest_healthy_within_fit() -> None:
    base = _sample()
    early = dataclasses.replace(base, iode=1, toe_s=28_800, toc_s=28_800)
    later = dataclasses.replace(base, iode=2, toe_s=36_000, toc_s=36_000)
    sick = dataclasses.replace(base, iode=3, toe_s=32_400, toc_s=32_400, flags=1 << 4)
    store = EphemerisStore([early, later, sick])
    week_s = 1800 * SECONDS_PER_WEEK
    pick = store.select(14, week_s + 32_000.0)
    assert pick is not None and pick[0].iode == 1  # 3200 s from early, 4000 from later
    pick = store.select(14, week_s + 33_000.0)
    assert pick is not None and pick[0].iode == 2  # the unhealthy one is nearer, skipped
    assert store.select(14, week_s + 36_000.0 + 7_201.0) is None  # beyond 2 h of t_oe
    assert store.select(7, week_s + 36_000.0) is None
    replaced = dataclasses.replace(later, af0_s=0.0)
    store.add(replaced)
    assert len(store) == 3
    pick = store.select(14, week_s + 36_000.0)
    assert pick is not None and pick[0] == replaced
    assert math.isclose(store.latest_toe_gps_s or 0.0, week_s + 36_000.0)
