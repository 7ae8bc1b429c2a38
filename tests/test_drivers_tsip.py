"""TSIP v0/v1 decoding from packets built with known values (the real logs are covered by
test_drivers_gpsd_logs.py)."""

from __future__ import annotations

import calendar
import math
import struct
from datetime import date
from functools import reduce
from operator import xor

import pytest

from markovgps.drivers.decoder import StreamDecoder
from markovgps.drivers.epoch import Epoch, FixMode, FixStatus
from markovgps.drivers.sky import Sky

GPS_EPOCH = calendar.timegm((1980, 1, 6, 0, 0, 0, 0, 0, 0))
WEEK = 2200  # 2022-03-06
LEAP = 18
LAT_DEG, LON_DEG, ALT_M = 44.0688674, -121.3141093, 1117.061


def tsip(packet: bytes) -> bytes:
    return b"\x10" + packet.replace(b"\x10", b"\x10\x10") + b"\x10\x03"


def tsip1(packet_id: int, subid: int, data: bytes) -> bytes:
    body = bytes([packet_id, subid]) + struct.pack(">H", len(data) + 2) + b"\x02" + data
    return tsip(body + bytes([reduce(xor, body, 0)]))


def utc_of(week: int, tow_s: float, leap_s: int = LEAP) -> float:
    return GPS_EPOCH + week * 604_800 + tow_s - leap_s


def decode(stream: bytes, hint: date | None = None) -> list[object]:
    decoder = StreamDecoder("tsip-test", hint)
    reports = decoder.feed(stream) + decoder.flush()
    assert decoder.counters.unparsed == 0
    assert decoder.counters.bytes_discarded == 0
    return reports


def only_epochs(reports: list[object]) -> list[Epoch]:
    return [r for r in reports if isinstance(r, Epoch)]


def gps_time(tow_s: float, week: int = WEEK) -> bytes:
    return tsip(b"\x41" + struct.pack(">fHf", tow_s, week, float(LEAP)))


def sp_lla(tow_s: float, alt_m: float = ALT_M) -> bytes:
    return tsip(
        b"\x4a"
        + struct.pack(">5f", math.radians(LAT_DEG), math.radians(LON_DEG), alt_m, 12.5, tow_s)
    )


def dp_lla(tow_s: float) -> bytes:
    data = struct.pack(">4df", math.radians(LAT_DEG), math.radians(LON_DEG), ALT_M, 3.0, tow_s)
    return tsip(b"\x84" + data)


def vel_enu(tow_s: float) -> bytes:
    return tsip(b"\x56" + struct.pack(">5f", 1.5, -0.5, 0.25, 0.0, tow_s))


def all_in_view(dimension: int, prns: tuple[int, ...]) -> bytes:
    head = bytes([(len(prns) << 4) | dimension]) + struct.pack(">4f", 1.8, 1.0, 1.5, 0.9)
    return tsip(b"\x6d" + head + bytes(prns))


def test_single_precision_fix_with_time_velocity_and_dops() -> None:
    stream = b""
    for tow in (100.0, 101.0, 102.0):
        stream += gps_time(tow + 0.5) + sp_lla(tow) + vel_enu(tow) + all_in_view(4, (3, 7, 16, 19))
    got = only_epochs(decode(stream))
    assert [e.time_s for e in got] == [utc_of(WEEK, t) for t in (100.0, 101.0, 102.0)]
    epoch = got[-1]
    assert epoch.mode == FixMode.FIX_3D and epoch.status == FixStatus.AUTONOMOUS
    assert epoch.lat_deg == pytest.approx(LAT_DEG, abs=1e-5)  # float32 radians
    assert epoch.lon_deg == pytest.approx(LON_DEG, abs=1e-5)
    assert epoch.alt_hae_m == pytest.approx(ALT_M, abs=1e-3) and epoch.alt_msl_m is None
    assert epoch.vel_enu_mps == (1.5, -0.5, 0.25)
    assert epoch.satellites_used == 4
    assert epoch.dops is not None and epoch.dops.pdop == pytest.approx(1.8)


def test_epoch_is_emitted_at_the_learned_ender() -> None:
    decoder = StreamDecoder("t")
    cycles = [dp_lla(t) + all_in_view(4, (1, 2, 3, 4)) for t in (10.0, 11.0, 12.0)]
    decoder.feed(gps_time(9.5) + cycles[0] + cycles[1])
    assert decoder.tsip.ender == "6D"
    assert only_epochs(decoder.feed(cycles[2][:-1])) == []  # 0x6D not complete yet
    assert [e.time_s for e in only_epochs(decoder.feed(cycles[2][-1:]))] == [utc_of(WEEK, 12.0)]


def test_double_precision_fix_and_msl_height_option() -> None:
    io_options_msl = tsip(b"\x55" + bytes([0x16, 0x02, 0x00, 0x08]))
    reports = decode(io_options_msl + gps_time(5.0) + dp_lla(5.0) + all_in_view(3, (1, 2, 3)))
    epoch = only_epochs(reports)[0]
    assert epoch.lat_deg == pytest.approx(LAT_DEG, abs=1e-12)
    assert epoch.mode == FixMode.FIX_2D  # dimension 3 = 2D: no height reported
    reports = decode(io_options_msl + gps_time(5.0) + dp_lla(5.0) + all_in_view(4, (1, 2, 3, 4)))
    epoch = only_epochs(reports)[0]
    assert epoch.alt_msl_m == pytest.approx(ALT_M) and epoch.alt_hae_m is None


def test_no_position_before_the_receiver_sent_a_week() -> None:
    assert only_epochs(decode(sp_lla(7.0))) == []


def last_fix_extra(week: int, tow_ms: int, leap_s: int, flags: int = 0) -> bytes:
    lat = round(LAT_DEG / 180.0 * 2**31)
    lon = round((LON_DEG + 360.0) / 180.0 * 2**31)  # sent as unsigned semicircles
    head = struct.pack(
        ">BBhhhIiIiBBBBBBH",
        0x20,
        0,
        200,
        -100,
        20,
        tow_ms,
        lat,
        lon,
        1_117_061,
        0,
        0,
        1,
        flags,
        5,
        leap_s,
        week,
    )
    return tsip(b"\x8f" + head + bytes(24))  # 56 data bytes: 5 PRN/IODE pairs + padding


@pytest.mark.parametrize("sent_week", [WEEK, WEEK - 1024])
def test_last_fix_extra_and_its_week_rollover(sent_week: int) -> None:
    epoch = only_epochs(decode(last_fix_extra(sent_week, 345_600_250, LEAP)))[0]
    assert epoch.time_s == pytest.approx(utc_of(WEEK, 345_600.25))
    assert epoch.lat_deg == pytest.approx(LAT_DEG, abs=1e-7)
    assert epoch.lon_deg == pytest.approx(LON_DEG, abs=1e-7)
    assert epoch.alt_hae_m == pytest.approx(ALT_M)
    assert epoch.vel_enu_mps == pytest.approx((1.0, -0.5, 0.1))
    assert epoch.mode == FixMode.FIX_3D and epoch.satellites_used == 5


def test_last_fix_extra_2d_dgps_and_no_fix_flags() -> None:
    epoch = only_epochs(decode(last_fix_extra(WEEK, 1000, LEAP, flags=0x06)))[0]
    assert (epoch.mode, epoch.status) == (FixMode.FIX_2D, FixStatus.DGPS)
    epoch = only_epochs(decode(last_fix_extra(WEEK, 1000, LEAP, flags=0x01)))[0]
    assert epoch.mode == FixMode.NO_FIX and epoch.lat_deg is None


def test_week_is_resolved_near_the_date_hint() -> None:
    hint = date(2022, 3, 7)
    epoch = only_epochs(decode(last_fix_extra(WEEK % 1024, 5000, LEAP), hint))[0]
    assert epoch.time_s == pytest.approx(utc_of(WEEK, 5.0))


def timing_packets(tow_s: int, receiver_mode: int = 7) -> bytes:
    primary = struct.pack(">BIHhB", 0xAB, tow_s, WEEK, LEAP, 3) + bytes(7)
    supplemental = (
        bytes([0xAC, receiver_mode])
        + bytes(34)
        + struct.pack(">3d", math.radians(LAT_DEG), math.radians(LON_DEG), ALT_M)
        + bytes(8)
    )
    return tsip(b"\x8f" + primary) + tsip(b"\x8f" + supplemental)


def test_resolution_timing_superpackets() -> None:
    got = only_epochs(decode(timing_packets(600) + timing_packets(601)))
    assert [e.time_s for e in got] == [utc_of(WEEK, 600), utc_of(WEEK, 601)]
    assert got[0].status == FixStatus.TIME_ONLY and got[0].mode == FixMode.FIX_3D
    assert got[0].lat_deg == pytest.approx(LAT_DEG, abs=1e-12)
    assert got[0].alt_hae_m == pytest.approx(ALT_M)


def tsip1_cycle(
    tow_s: int, surveyed: bool, *, fix_type: int = 2, status: int | None = None, pdop: float = 1.7
) -> bytes:
    a100 = struct.pack(">IHBBBBBHBBBhfff", tow_s, WEEK, 0, 0, 0, 1, 1, 2022, 0, 0, 3, LEAP, 0, 0, 0)
    a111 = struct.pack(
        ">BBddd6f", 1 if surveyed else 0, fix_type, LAT_DEG, LON_DEG, ALT_M, 0.5, 0.25, -0.125,
        pdop, 3, 4,
    )  # fmt: skip
    a200 = struct.pack(">BBBfffII", 1, 1, 12, 123.0, 45.0, 41.5, 0b111, tow_s)
    if status is None:
        status = 255 if surveyed else 0
    a311 = struct.pack(">BBB5f", 6, status, 100, pdop, 0.9, 1.4, 1.0, 30.0)
    return (
        tsip1(0xA1, 0x00, a100)
        + tsip1(0xA1, 0x11, a111)
        + tsip1(0xA2, 0x00, a200)
        + tsip1(0xA3, 0x11, a311)
    )


def test_tsip_v1_position_time_and_satellites() -> None:
    reports = decode(tsip1_cycle(86_400, False) + tsip1_cycle(86_401, True))
    got = only_epochs(reports)
    assert [e.time_s for e in got] == [utc_of(WEEK, 86_400), utc_of(WEEK, 86_401)]
    assert got[0].status == FixStatus.AUTONOMOUS and got[1].status == FixStatus.TIME_ONLY
    assert (got[1].lat_deg, got[1].lon_deg, got[1].alt_hae_m) == (LAT_DEG, LON_DEG, ALT_M)
    assert got[1].vel_enu_mps == (0.5, 0.25, -0.125)
    assert got[1].protocol == "tsip1"
    assert got[1].dops is not None and got[1].dops.hdop == pytest.approx(0.9)
    skies = [r for r in reports if isinstance(r, Sky)]
    assert skies and skies[0].satellites[0].prn == 12 and skies[0].satellites[0].used


@pytest.mark.parametrize("status", [1, 255])
def test_tsip_v1_dead_reckoning_keeps_the_position_as_a_3d_fix(status: int) -> None:
    # gpsd (driver_tsip.c, 0xA3-11): status 1 or 255 makes the fix 3-D whatever 0xA1-11's fix
    # type said, and a PDOP over 10 means dead reckoning; the receiver goes on sending
    # positions, and gpsd serves them.
    got = only_epochs(decode(tsip1_cycle(500, False, fix_type=0, status=status, pdop=25.0)))
    assert len(got) == 1
    assert (got[0].mode, got[0].status) == (FixMode.FIX_3D, FixStatus.DEAD_RECKONING)
    assert (got[0].lat_deg, got[0].lon_deg, got[0].alt_hae_m) == (LAT_DEG, LON_DEG, ALT_M)
    # a PDOP of 10 or less is no dead reckoning; no fix stays no fix for status 2 and 3
    normal = only_epochs(decode(tsip1_cycle(500, False, fix_type=2, status=0, pdop=2.0)))[0]
    assert (normal.mode, normal.status) == (FixMode.FIX_3D, FixStatus.AUTONOMOUS)
    lost = only_epochs(decode(tsip1_cycle(500, False, fix_type=0, status=3, pdop=2.0)))[0]
    assert lost.mode == FixMode.NO_FIX and lost.lat_deg is None


def compact_fix(tow_ms: int, flags: int = 0x20, week: int = WEEK) -> bytes:
    """0x8F-23 with the test position, 1 m/s east, -0.5 north, 0.1 up (0.02 m/s units)."""
    lat = round(LAT_DEG / 180.0 * 2**31)
    lon = round((LON_DEG % 360.0) / 180.0 * 2**31)  # unsigned: east of 180 is > 2^31
    data = struct.pack(">BIHBBiIihhh", 0x23, tow_ms, week, LEAP, flags, lat, lon,
                       round(ALT_M * 1000), 50, -25, 5)  # fmt: skip
    return tsip(b"\x8f" + data + bytes(2))  # 29 data bytes


def test_compact_fix_superpacket() -> None:
    # gpsd's decode_x8f_23: Copernicus II sends its fixes as 8F-23, with 0x6D for the DOPs
    stream = compact_fix(345_600_250) + all_in_view(4, (3, 7, 11, 19)) + compact_fix(345_601_250)
    got = only_epochs(decode(stream))
    assert [e.time_s for e in got] == [utc_of(WEEK, 345_600.25), utc_of(WEEK, 345_601.25)]
    first = got[0]
    assert first.lat_deg == pytest.approx(LAT_DEG, abs=1e-7)
    assert first.lon_deg == pytest.approx(LON_DEG, abs=1e-7)
    assert first.alt_hae_m == pytest.approx(ALT_M)
    assert first.vel_enu_mps == pytest.approx((1.0, -0.5, 0.1))
    assert (first.mode, first.status) == (FixMode.FIX_3D, FixStatus.AUTONOMOUS)
    assert first.satellites_used == 4
    assert first.dops is not None and first.dops.pdop == pytest.approx(1.8)
    slow = only_epochs(decode(compact_fix(1000, flags=0x06)))[0]  # 0.005 m/s units, 2-D DGPS
    assert (slow.mode, slow.status) == (FixMode.FIX_2D, FixStatus.DGPS)
    assert slow.vel_enu_mps == pytest.approx((0.25, -0.125, 0.025))
    assert only_epochs(decode(compact_fix(1000, flags=0x01)))[0].mode == FixMode.NO_FIX


def test_truncated_packet_of_a_decoded_type_is_counted() -> None:
    decoder = StreamDecoder("t")
    bad_8f20 = tsip(b"\x8f\x20" + bytes(40))  # 41 data bytes: 8F-20 needs 56 or 64
    decoder.feed(bad_8f20 + gps_time(1.0))
    assert decoder.counters.unparsed == 1


def test_one_epoch_per_time_tag_even_when_a_packet_repeats() -> None:
    decoder = StreamDecoder("t")
    cycles = [dp_lla(t) + all_in_view(4, (1, 2, 3, 4)) for t in (20.0, 21.0, 22.0)]
    reports = decoder.feed(gps_time(19.5) + cycles[0] + cycles[1] + cycles[2])
    reports += decoder.feed(dp_lla(22.0)) + decoder.flush()  # a repeat after 22.0 went out
    assert [e.time_s for e in only_epochs(reports)] == [utc_of(WEEK, t) for t in (20, 21, 22)]
    assert decoder.counters.late_sentences == 1
