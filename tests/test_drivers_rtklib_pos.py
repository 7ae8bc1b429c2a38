"""RTKLIB solution files (.pos) as sessions: drivers/rtklib_pos.py through the stream decoder."""

from __future__ import annotations

import calendar
import itertools
import math
from pathlib import Path

import pytest

from markovgps.core.frames import LocalFrame, geodetic_to_ecef_scalar
from markovgps.drivers.decoder import StreamDecoder
from markovgps.drivers.epoch import Epoch, FixMode, FixStatus
from markovgps.drivers.nmea_out import gga_sentence, rmc_sentence
from markovgps.drivers.rtklib_pos import PosDecoder, looks_like_pos
from markovgps.drivers.session_files import read_session_bytes

GPS_UTC_2023_S = 18  # GPS - UTC since 2017-01-01


def _epochs(path: Path) -> tuple[list[Epoch], StreamDecoder]:
    decoder = StreamDecoder(str(path))
    reports = decoder.feed(read_session_bytes(path)) + decoder.flush()
    return [r for r in reports if isinstance(r, Epoch)], decoder


def _data_lines(path: Path) -> list[str]:
    return [ln for ln in path.read_text().splitlines() if ln.strip() and not ln.startswith("%")]


def test_nagoya_rover_pos_epochs(real_testdata: Path) -> None:
    path = real_testdata / "nagoya-urban-drive" / "rover_1Hz_spp.pos"
    epochs, decoder = _epochs(path)
    assert len(epochs) == len(_data_lines(path)) == 550
    assert decoder.counters.unparsed == 0
    first = epochs[0]
    # 2023/07/11 06:04:30.000 GPST, 35.165393934 136.881442407 39.6452 Q 5 ns 20,
    # sdn 3.4239 sde 3.9531 sdu 8.3145, vn 0.01294 ve 0.04308 vu 0.02656 (the file's first line)
    gpst = calendar.timegm((2023, 7, 11, 6, 4, 30))
    assert first.time_s == gpst - GPS_UTC_2023_S
    assert (first.lat_deg, first.lon_deg, first.alt_hae_m) == (35.165393934, 136.881442407, 39.6452)
    assert first.alt_msl_m is None
    assert first.status is FixStatus.AUTONOMOUS and first.mode is FixMode.FIX_3D
    assert first.satellites_used == 20
    assert first.sigmas is not None
    assert (first.sigmas.lat_m, first.sigmas.lon_m, first.sigmas.alt_m) == (3.4239, 3.9531, 8.3145)
    assert first.vel_enu_mps == (0.04308, 0.01294, 0.02656)
    times = [e.time_s for e in epochs]
    assert times == sorted(times)
    assert max(b - a for a, b in itertools.pairwise(times) if a and b) == 69.0


def test_nagoya_reference_pos_has_no_velocity(real_testdata: Path) -> None:
    path = real_testdata / "nagoya-urban-drive" / "reference_1Hz.pos"
    epochs, _ = _epochs(path)
    assert len(epochs) == 1231
    assert all(e.status is FixStatus.RTK_FIXED and e.vel_enu_mps is None for e in epochs)
    last = epochs[-1]  # 2023/07/11 06:25:00.000 35.165369810 136.881266700 41.5520
    assert last.time_s == calendar.timegm((2023, 7, 11, 6, 25, 0)) - GPS_UTC_2023_S
    assert (last.lat_deg, last.lon_deg, last.alt_hae_m) == (35.16536981, 136.8812667, 41.552)


def test_pos_equals_the_gga_rmc_conversion(real_testdata: Path) -> None:
    """Issue 9's route: each .pos epoch as GGA + RMC (UTC = GPST - 18 s, speed and track from
    vn/ve), decoded as NMEA. The .pos driver gives the same epochs: times, positions (to the
    1e-7 arc minutes of the sentences), heights (mm) and horizontal velocity."""
    path = real_testdata / "nagoya-urban-drive" / "rover_1Hz_spp.pos"
    pos_epochs, _ = _epochs(path)
    nmea = b""
    for e in pos_epochs:
        assert e.time_s is not None and e.vel_enu_mps is not None
        ve, vn, _ = e.vel_enu_mps
        common = {"time_s": e.time_s, "lat_deg": e.lat_deg, "lon_deg": e.lon_deg}
        nmea += gga_sentence(
            **common, quality=1, alt_msl_m=e.alt_hae_m, geoid_sep_m=0.0, satellites_used=20
        )
        nmea += rmc_sentence(
            **common,
            valid=True,
            speed_mps=math.hypot(ve, vn),
            track_deg=math.degrees(math.atan2(ve, vn)) % 360.0,
        )
    decoder = StreamDecoder("nmea")
    nmea_epochs = [r for r in decoder.feed(nmea) + decoder.flush() if isinstance(r, Epoch)]
    assert [e.time_s for e in nmea_epochs] == [e.time_s for e in pos_epochs]
    for p, n in zip(pos_epochs, nmea_epochs, strict=True):
        assert n.lat_deg == pytest.approx(p.lat_deg, abs=2e-9)
        assert n.lon_deg == pytest.approx(p.lon_deg, abs=2e-9)
        assert n.alt_msl_m is not None and p.alt_hae_m is not None
        assert n.alt_msl_m + (n.geoid_sep_m or 0.0) == pytest.approx(
            p.alt_hae_m, abs=5.01e-4
        )  # 3 decimals
        assert p.status is n.status and p.mode is n.mode
        assert p.vel_enu_mps is not None and n.speed_mps is not None and n.track_deg is not None
        ve, vn, _ = p.vel_enu_mps
        # RMC: knots to 3 decimals (0.26 mm/s), track to 0.01 degree
        assert n.speed_mps == pytest.approx(math.hypot(ve, vn), abs=3e-4)
        t = math.radians(n.track_deg)
        assert n.speed_mps * math.sin(t) == pytest.approx(ve, abs=3e-4 + 2e-4 * n.speed_mps)
        assert n.speed_mps * math.cos(t) == pytest.approx(vn, abs=3e-4 + 2e-4 * n.speed_mps)


ECEF_POS = """\
% program   : RNX2RTKP ver.2.4.3
% (x/y/z-ecef=WGS84,Q=1:fix,2:float,3:sbas,4:dgps,5:single,6:ppp,ns=# of satellites)
%  UTC   x-ecef(m) y-ecef(m) z-ecef(m) Q ns sdx(m) sdy(m) sdz(m) sdxy(m) sdyz(m) sdzx(m) age(s)
2024/06/24 08:20:00.000 {x:.4f} {y:.4f} {z:.4f} 4 12 1.0 1.0 1.0 0.0 0.0 0.0 0.0
2024/06/24 08:20:01.000 garbage
"""


def test_ecef_form_in_utc() -> None:
    x, y, z = geodetic_to_ecef_scalar(35.13469901, 136.97757549, 104.8626)
    decoder = PosDecoder("t")
    text = ECEF_POS.format(x=x, y=y, z=z).encode()
    epochs = decoder.feed(text[:100]) + decoder.feed(text[100:]) + decoder.flush()
    assert len(epochs) == 1 and decoder.bad_lines == 1
    e = epochs[0]
    assert e.time_s == calendar.timegm((2024, 6, 24, 8, 20, 0))
    assert e.lat_deg == pytest.approx(35.13469901, abs=1e-9)
    assert e.lon_deg == pytest.approx(136.97757549, abs=1e-9)
    assert e.alt_hae_m == pytest.approx(104.8626, abs=1e-3)
    assert e.status is FixStatus.DGPS
    assert e.sigmas is not None  # an isotropic 1 m stays 1 m in any rotation
    assert (e.sigmas.lat_m, e.sigmas.lon_m, e.sigmas.alt_m) == pytest.approx((1.0, 1.0, 1.0))


def test_enu_baseline_form_and_week_tow_time() -> None:
    ref = LocalFrame(35.0, 137.0, 50.0)
    text = (
        b"% ref pos   :  35.000000000  137.000000000   50.0000\n"
        b"%  GPST          e-baseline(m)  n-baseline(m)  u-baseline(m)   Q  ns\n"
        b"2270 108000.000   100.0000   -50.0000   2.0000   2   9\n"
    )
    decoder = PosDecoder("t")
    (e,) = decoder.feed(text)
    assert e.time_s == 315_964_800 + 2270 * 604_800 + 108_000 - GPS_UTC_2023_S
    assert e.status is FixStatus.RTK_FLOAT
    assert e.lat_deg is not None and e.lon_deg is not None and e.alt_hae_m is not None
    east, north, up = ref.enu_of(e.lat_deg, e.lon_deg, e.alt_hae_m)
    assert (east, north, up) == pytest.approx((100.0, -50.0, 2.0), abs=1e-6)


def test_geodetic_height_is_msl_and_q0_is_no_fix() -> None:
    text = (
        b"% (lat/lon/height=WGS84/geodetic,Q=1:fix,2:float,3:sbas,4:dgps,5:single,6:ppp)\n"
        b"%  GPST                  latitude(deg) longitude(deg)  height(m)   Q  ns\n"
        b"2023/07/11 06:04:30.000   35.1 136.8   2.5   0   3\n"
    )
    (e,) = PosDecoder("t").feed(text)
    assert e.alt_msl_m == 2.5 and e.alt_hae_m is None and e.mode is FixMode.NO_FIX


def test_only_a_percent_header_starts_a_solution_stream() -> None:
    assert looks_like_pos(b"% program   : RTKLIB\n")
    assert looks_like_pos(b"\r\n%  GPST  latitude(deg)")
    assert not looks_like_pos(b"$GPGGA,1*00\r\n")
    assert not looks_like_pos(b"%ABC")


def test_a_gzipped_pos_replays_through_the_replay_source(
    real_testdata: Path, tmp_path: Path
) -> None:
    """The replay source and read_session_file take a .gz as its content (by its magic)."""
    import gzip

    from markovgps.core.errors import EndOfSourceError
    from markovgps.drivers.sources.replay import ReplaySource
    from markovgps.drivers.sources.uri import ReplaySettings

    text = (real_testdata / "nagoya-urban-drive" / "rover_1Hz_spp.pos").read_bytes()
    packed = tmp_path / "rover.pos.gz"
    packed.write_bytes(gzip.compress(text))
    source = ReplaySource(ReplaySettings(str(packed), speed=math.inf))
    decoder = StreamDecoder(source.path)
    reports: list[object] = []
    with source:
        while True:
            try:
                chunk = source.read(1.0)
            except EndOfSourceError:
                break
            if chunk is not None:
                reports.extend(decoder.feed(chunk.data, chunk.rx_time_s))
    reports.extend(decoder.flush())
    replayed = [r.time_s for r in reports if isinstance(r, Epoch)]
    assert replayed == [e.time_s for e in _epochs(packed)[0]]
    assert len(replayed) == 550
