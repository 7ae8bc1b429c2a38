"""Truth readers (daemon/tracking/truth.py): each form of --truth, on real and small files."""

from __future__ import annotations

import calendar
import gzip
import math
from pathlib import Path

import numpy as np
import pytest

from markovgps.core.frames import LocalFrame, geodetic_to_ecef_scalar
from markovgps.daemon.tracking.truth import Truth, TruthError, load_truth, mean_point
from markovgps.drivers.nmea_out import gga_sentence, rmc_sentence

SPAN = "f9k-span-drive/MTV.Local1.SPAN.20200206-181434.gga"
F9K_START_S = calendar.timegm((2020, 2, 7, 2, 14, 17))  # the F9K log's first RMC


def test_span_gga_dated_from_the_session(real_testdata: Path) -> None:
    path = real_testdata / SPAN
    truth = load_truth(str(path), session_start_s=F9K_START_S)
    lines = path.read_text().splitlines()
    assert truth.epochs == sum(1 for ln in lines if ln.startswith("$GPGGA")) == 1748
    # every RMC of this file has a wrong checksum: skipped and counted
    assert truth.skipped == sum(1 for ln in lines if ln.startswith("$GPRMC")) == 1748
    assert truth.time_s is not None
    # $GPGGA,021331.00,3725.5838626,N,12205.6186063,W,1,15,1.0,6.83,M,-32.64,M,,*55
    assert truth.time_s[0] == calendar.timegm((2020, 2, 7, 2, 13, 31))
    assert truth.lat_deg[0] == pytest.approx(37 + 25.5838626 / 60, abs=1e-12)
    assert truth.lon_deg[0] == pytest.approx(-(122 + 5.6186063 / 60), abs=1e-12)
    assert truth.alt_hae_m[0] == pytest.approx(6.83 - 32.64, abs=1e-9)
    assert np.all(np.diff(truth.time_s) > 0)


def test_gga_without_the_session_date_is_an_error(real_testdata: Path) -> None:
    with pytest.raises(TruthError, match="date"):
        load_truth(str(real_testdata / SPAN))


def test_gga_dates_roll_over_at_midnight(tmp_path: Path) -> None:
    day = calendar.timegm((2021, 5, 1, 0, 0, 0))
    text = b"".join(
        gga_sentence(
            time_s=t, lat_deg=10.0, lon_deg=20.0, quality=1, alt_msl_m=5.0, geoid_sep_m=1.0
        )
        for t in (day - 2.0, day - 1.0, day, day + 1.0)
    )
    path = tmp_path / "ref.nmea"
    path.write_bytes(text)
    truth = load_truth(str(path), session_start_s=day - 3600.0)
    assert truth.time_s is not None
    assert list(truth.time_s) == [day - 2.0, day - 1.0, day, day + 1.0]
    assert truth.alt_hae_m == pytest.approx([6.0] * 4)


def test_dated_nmea_reads_as_a_session(tmp_path: Path) -> None:
    t0 = calendar.timegm((2021, 5, 1, 12, 0, 0))
    text = b""
    for k in range(3):
        text += gga_sentence(
            time_s=t0 + k, lat_deg=10.0, lon_deg=20.0, quality=1, alt_msl_m=5.0, geoid_sep_m=1.0
        )
        text += rmc_sentence(time_s=t0 + k, valid=True, lat_deg=10.0, lon_deg=20.0)
    path = tmp_path / "ref.nmea.gz"
    path.write_bytes(gzip.compress(text))
    truth = load_truth(str(path))  # no session date needed: RMC dates it
    assert truth.time_s is not None and list(truth.time_s) == [t0, t0 + 1, t0 + 2]


def test_nagoya_reference_pos(real_testdata: Path) -> None:
    truth = load_truth(str(real_testdata / "nagoya-urban-drive" / "reference_1Hz.pos"))
    assert truth.epochs == 1231 and truth.skipped == 0
    assert truth.time_s is not None
    # first line: 2023/07/11 06:04:30.000 GPST = 06:04:12 UTC, 35.165361090 136.881408660 41.3910
    assert truth.time_s[0] == calendar.timegm((2023, 7, 11, 6, 4, 12))
    assert (truth.lat_deg[0], truth.lon_deg[0], truth.alt_hae_m[0]) == (
        35.16536109,
        136.88140866,
        41.391,
    )


def test_csv_with_iso_or_posix_times(tmp_path: Path) -> None:
    t0 = calendar.timegm((2022, 1, 2, 3, 4, 5))
    iso = tmp_path / "iso.csv"
    iso.write_text(
        "time_iso,lat_deg,lon_deg,alt_hae_m\n"
        "2022-01-02T03:04:05Z,1.5,2.5,3.5\n"
        "2022-01-02T03:04:06.5,1.6,2.6,3.6\n"
        "not a time,1,2,3\n"
    )
    truth = load_truth(str(iso))
    assert truth.time_s is not None and list(truth.time_s) == [t0, t0 + 1.5]
    assert truth.skipped == 1 and list(truth.lat_deg) == [1.5, 1.6]
    posix = tmp_path / "posix.csv.gz"
    posix.write_bytes(gzip.compress(f"lat_deg,lon_deg,alt_hae_m,time_s\n1,2,3,{t0}\n".encode()))
    truth = load_truth(str(posix))
    assert truth.time_s is not None and list(truth.time_s) == [t0]
    bad = tmp_path / "bad.csv"
    bad.write_text("time_s,lat_deg,lon_deg\n1,2,3\n")
    with pytest.raises(TruthError, match="alt_hae_m"):
        load_truth(str(bad))


def test_surveyed_points() -> None:
    fix = load_truth("fix:-37.7852,145.1254,157.5")
    assert fix.time_s is None
    assert fix.at([0.0, 1e9]) == pytest.approx(np.array([[-37.7852, 145.1254, 157.5]] * 2))
    x, y, z = geodetic_to_ecef_scalar(35.13469901, 136.97757549, 104.8626)
    ecef = load_truth(f"ecef:{x!r},{y!r},{z!r}")
    assert ecef.at([0.0])[0] == pytest.approx([35.13469901, 136.97757549, 104.8626], abs=1e-8)
    for bad in ("fix:1,2", "fix:a,b,c", "ecef:1,2,3,4", "fix:91,0,0", "no-such-file"):
        with pytest.raises(TruthError):
            load_truth(bad)


def test_mean_is_taken_in_ecef() -> None:
    """Two points 100 m east and west of a site in its tangent plane: their ECEF mean is the
    site itself, where a mean of their heights would be d^2 / 2R = 0.8 mm above it."""
    frame = LocalFrame(45.0, 7.0, 300.0)
    lat, lon, alt = frame.to_geodetic(np.array([-100.0, 100.0]), np.zeros(2), np.zeros(2))
    assert alt - 300.0 == pytest.approx([100.0**2 / (2 * 6.38e6)] * 2, rel=0.01)
    truth = load_truth("mean", own_positions=np.column_stack((lat, lon, alt)))
    east, north, up = frame.enu_of(truth.lat_deg[0], truth.lon_deg[0], truth.alt_hae_m[0])
    assert (east, north, up) == pytest.approx((0.0, 0.0, 0.0), abs=1e-6)
    with pytest.raises(TruthError):
        load_truth("mean")
    with pytest.raises(TruthError):
        mean_point(np.full((2, 3), math.nan), "nothing")


def test_mean_of_another_file(tmp_path: Path) -> None:
    t0 = calendar.timegm((2021, 5, 1, 12, 0, 0))
    text = b""
    for k, lat in enumerate((10.0, 10.0002)):
        common = {"time_s": t0 + k, "lat_deg": lat, "lon_deg": 20.0}
        text += gga_sentence(**common, quality=1, alt_msl_m=5.0, geoid_sep_m=1.0)
        text += rmc_sentence(**common, valid=True)
    path = tmp_path / "other.nmea"
    path.write_bytes(text)
    truth = load_truth(f"mean:{path}")
    assert truth.time_s is None
    assert truth.lat_deg[0] == pytest.approx(10.0001, abs=1e-9)
    assert truth.alt_hae_m[0] == pytest.approx(6.0, abs=1e-3)


def test_matching_to_the_tenth_of_a_second() -> None:
    times = np.array([100.0, 101.0, 102.5])
    ones = np.ones(3)
    truth = Truth("t", times, ones * [1.0, 2.0, 3.0], ones, ones)
    got = truth.at([100.04, 100.96, 101.5, 102.45, 99.0, 103.0])
    assert list(got[:, 0][:2]) == [1.0, 2.0]
    assert math.isnan(got[2, 0])  # 0.5 s from either
    assert got[3, 0] == 3.0
    assert np.isnan(got[4:, 0]).all()
