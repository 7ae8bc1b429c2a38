"""NMEA sentences built from a smoothed fix, parsed back with pynmeagps (an independent parser)."""

from __future__ import annotations

import math

import pytest
from pynmeagps import NMEAReader

from markovgps.daemon.service import nmea_fix as nmea_out
from markovgps.daemon.service.gpsd_json import FixUncertainty
from markovgps.drivers import nmea_out as nmea_writers
from markovgps.drivers.epoch import Dops, Epoch, FixMode, FixStatus

EPOCH = Epoch(
    device="d",
    time_s=1454505319.996,  # rounds to 13:15:20.00 on 2016-02-03
    mode=FixMode.FIX_3D,
    status=FixStatus.DGPS,
    lat_deg=-41.8976651234,
    lon_deg=-87.6439396,
    alt_hae_m=100.0,
    geoid_sep_m=-33.8,
    speed_mps=1.0,
    track_deg=45.0,
    satellites_used=8,
    dops=Dops(hdop=0.9),
)
UNCERTAINTY = FixUncertainty(sigma_e_m=1.0, sigma_n_m=2.0, sigma_u_m=3.0, cov_en_m2=0.5)


def _parsed(data: bytes) -> list[object]:
    lines = data.splitlines(keepends=True)
    assert all(line.endswith(b"\r\n") for line in lines)
    return [NMEAReader.parse(line, validate=3) for line in lines]  # checksum checked


def test_fix_sentences_round_trip_through_pynmeagps() -> None:
    gga, rmc, gst = _parsed(nmea_out.fix_sentences(EPOCH, UNCERTAINTY))
    assert gga.msgID == "GGA" and rmc.msgID == "RMC" and gst.msgID == "GST"
    assert str(gga.time) == "13:15:20" and str(rmc.date) == "2016-02-03"
    for msg in (gga, rmc):
        assert msg.lat == pytest.approx(EPOCH.lat_deg, abs=1e-9)
        assert msg.lon == pytest.approx(EPOCH.lon_deg, abs=1e-9)
    assert (gga.quality, gga.numSV, gga.HDOP) == (2, 8, 0.9)
    assert gga.alt == pytest.approx(133.8) and gga.sep == pytest.approx(-33.8)
    assert rmc.status == "A" and rmc.posMode == "D"
    assert rmc.spd == pytest.approx(1.0 * 3600 / 1852, abs=1e-3) and rmc.cog == 45.0
    assert (gst.stdLat, gst.stdLong, gst.stdAlt) == (2.0, 1.0, 3.0)
    major = math.sqrt(2.5 + math.hypot(1.5, 0.5))
    assert gst.stdMajor == pytest.approx(major, abs=1e-3)


def test_no_fix_gives_invalid_sentences_and_no_gst() -> None:
    lost = Epoch(device="d", time_s=1.0e9, mode=FixMode.NO_FIX)
    gga, rmc = _parsed(nmea_out.fix_sentences(lost, UNCERTAINTY))
    assert gga.quality == 0 and rmc.status == "V" and rmc.posMode == "N"
    assert nmea_out.fix_sentences(Epoch(device="d", time_s=None, mode=FixMode.NO_FIX)) == b""


@pytest.mark.parametrize("lat_deg", [0.0, 89.99999999, -0.5, 59.99999999999])
def test_angles_never_print_60_minutes(lat_deg: float) -> None:
    data = nmea_writers.gga_sentence(time_s=0.0, lat_deg=lat_deg, lon_deg=179.999999999, quality=1)
    (gga,) = _parsed(data)
    assert gga.lat == pytest.approx(lat_deg, abs=1e-9)
    assert gga.lon == pytest.approx(179.999999999, abs=1e-9)
    fields = data.decode().split(",")
    assert float(fields[2][2:]) < 60.0 and float(fields[4][3:]) < 60.0


def test_checksum_matches_a_recorded_sentence() -> None:
    # $GPGST,131519.00,11,,,,0.70,0.49,1.1*53 from gpsd's nmea/isync.log
    assert nmea_writers.checksum("GPGST,131519.00,11,,,,0.70,0.49,1.1") == "53"
