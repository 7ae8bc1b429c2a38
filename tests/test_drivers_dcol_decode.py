"""DCOL decoder: frames, page reassembly, record 17/11, 0x55, GSOF, week handling."""

from __future__ import annotations

import dataclasses
import math
import random
import struct

from dcol_encode import (
    encode_gps_ephemeris,
    encode_ion_utc,
    encode_record11,
    encode_record17,
    genout_frames,
    gsof_current_time,
    gsof_dop,
    gsof_ecef,
    gsof_llh,
    gsof_position_time,
    gsof_sigma,
    gsof_velocity,
    rawdata_frames,
)
from hypothesis import given, settings
from hypothesis import strategies as st

from markovgps.core.gnss.types import GpsEphemeris, IonUtc
from markovgps.drivers.dcol import DcolDecoder, encode_packet, split_frames
from markovgps.drivers.epoch import Dops, Epoch, FixMode, FixStatus
from markovgps.drivers.gsof import GsofCurrentTime, GsofPositionTime, GsofSigma, GsofVelocity
from markovgps.drivers.trimble_records import (
    PositionRecord11,
    RawMeasurementEpoch,
    SvMeasurement,
)

HYPOTHESIS = settings(max_examples=120, derandomize=True, deadline=None)
GPS_EPOCH_UNIX_S = 315_964_800


def _sv(prn: int, k: int = 0) -> SvMeasurement:
    return SvMeasurement(
        prn=prn,
        flags1=0x71,
        flags2=0x00,
        elevation_deg=prn,
        azimuth_deg=-prn,
        l1_snr_db=40.25,
        l1_pseudorange_m=21_000_000.5 + prn + k,
        l1_phase_cycles=-110_000_000.25 - prn,
        l1_doppler_hz=-1000.5,
        l2_snr_db=31.5,
        l2_phase_cycles=-85_000_000.75,
        l2_pseudorange_m=21_000_000.5 + prn + k + 3.25,
    )


SVS = [_sv(prn) for prn in (1, 7, 13, 19, 25, 31)]


def _feed(
    decoder: DcolDecoder, frames: list[bytes], rx_time_s: float | None = None
) -> list[object]:
    out: list[object] = []
    for frame in frames:
        parsed, skipped = split_frames(frame)
        assert skipped == 0 and len(parsed) == 1
        status, kind, data = parsed[0]
        out += decoder.feed(status, kind, data, rx_time_s)
    return out


def _record17_frames(
    reply: int, tow_ms: float = 100_000_000.0, page_bytes: int = 64
) -> list[bytes]:
    payload = encode_record17(tow_ms, 0.0, SVS)
    return rawdata_frames(0, payload, reply=reply, rif=1, page_bytes=page_bytes)


# -- frames -------------------------------------------------------------------


def test_split_frames_reads_a_hand_made_frame_and_skips_damage() -> None:
    getraw = bytes.fromhex("020056030001005a03")  # checksum 0x56+3+0+1+0 = 0x5A
    bad_sum = bytes.fromhex("020056030001005b03")
    no_etx = bytes.fromhex("020056030001005a04")
    truncated = bytes.fromhex("020056030001")
    frames, skipped = split_frames(b"\x06" + bad_sum + getraw + no_etx + getraw + truncated)
    assert frames == [(0, 0x56, b"\x00\x01\x00")] * 2
    assert skipped == 1 + len(bad_sum) + len(no_etx) + len(truncated)


def test_encode_packet_matches_the_documented_checksum() -> None:
    # GETSERIAL: STX 00 06 00 checksum(0+6+0) ETX, from the receiverhelp packet table.
    assert encode_packet(0x06) == bytes((2, 0, 6, 0, 6, 3))
    assert encode_packet(0x57, b"\xff\xff", status=0x08)[-2] == (0x08 + 0x57 + 2 + 0x1FE) & 0xFF


# -- record 17 and paging -----------------------------------------------------


def _only_measurements(items: list[object]) -> list[RawMeasurementEpoch]:
    assert all(isinstance(x, RawMeasurementEpoch) for x in items)
    return [x for x in items if isinstance(x, RawMeasurementEpoch)]


def test_record17_in_pages_round_trips() -> None:
    frames = _record17_frames(reply=3)
    assert len(frames) > 3
    decoder = DcolDecoder("t", gps_week=2300)
    (epoch,) = _only_measurements(_feed(decoder, frames))
    assert epoch.measurements == tuple(SVS)
    assert (epoch.receive_tow_s, epoch.gps_week, epoch.clock_offset_s) == (100_000.0, 2300, None)
    assert epoch.concise and not epoch.enhanced
    # 2300 weeks + 100000 s GPS, 18 leap seconds (table) -> POSIX
    assert epoch.time_s == GPS_EPOCH_UNIX_S + 2300 * 604_800 + 100_000 - 18
    assert decoder.counters.unparsed == 0


def test_out_of_order_and_duplicate_pages() -> None:
    frames = _record17_frames(reply=9)
    shuffled = [frames[2], frames[0], frames[0], frames[3], *frames[4:], frames[1], frames[1]]
    decoder = DcolDecoder("t")
    (epoch,) = _only_measurements(_feed(decoder, shuffled))
    assert epoch.measurements == tuple(SVS)
    counts = decoder.counters
    assert counts.duplicate_pages == 2 and counts.out_of_order_pages >= 2
    assert counts.incomplete_messages == 0


def test_missing_page_drops_only_that_message() -> None:
    lost = _record17_frames(reply=1)
    del lost[1]
    decoder = DcolDecoder("t")
    assert _feed(decoder, lost, rx_time_s=1000.0) == []
    later = _feed(decoder, _record17_frames(reply=2, tow_ms=100_001_000.0), rx_time_s=1010.0)
    assert len(_only_measurements(later)) == 1
    assert decoder.counters.incomplete_messages == 1  # expired by age at the next page


def test_interleaved_replies_both_complete() -> None:
    first, second = _record17_frames(reply=10), _record17_frames(reply=11, tow_ms=100_001_000.0)
    mixed = [first[0], second[0], first[1], second[1], *second[2:], *first[2:]]
    epochs = _only_measurements(_feed(DcolDecoder("t"), mixed))
    assert sorted(e.receive_tow_s for e in epochs) == [100_000.0, 100_001.0]


def test_reply_number_reused_before_completion_restarts_the_message() -> None:
    stale = _record17_frames(reply=4)[:2]
    fresh = _record17_frames(reply=4, tow_ms=100_005_000.0)
    decoder = DcolDecoder("t")
    (epoch,) = _only_measurements(_feed(decoder, stale + fresh))
    assert epoch.receive_tow_s == 100_005.0
    assert decoder.counters.incomplete_messages == 1


def test_pending_messages_are_bounded() -> None:
    decoder = DcolDecoder("t")
    for reply in range(40):  # first pages only, no receive time: eviction by count
        _feed(decoder, _record17_frames(reply=reply)[:1])
    assert decoder.counters.incomplete_messages == 40 - 4


def test_expanded_enhanced_round_trip() -> None:
    svs = [
        dataclasses.replace(sv, l2_doppler_hz=-777.125, iode=9, l1_slip_count=1, l2_slip_count=2)
        for sv in SVS
    ]
    payload = encode_record17(5_000.0, 0.25, svs, concise=False, enhanced=True)
    (epoch,) = _only_measurements(_feed(DcolDecoder("t"), rawdata_frames(0, payload, 0, rif=2)))
    assert epoch.measurements == tuple(svs) and epoch.enhanced and not epoch.concise
    assert epoch.clock_offset_s == 0.00025


def test_bad_and_truncated_rawdata_is_counted_not_raised() -> None:
    decoder = DcolDecoder("t")
    payload = encode_record17(1000.0, 0.0, SVS)
    cut = rawdata_frames(0, payload[:-7], reply=0, rif=1, page_bytes=244)
    page_zero = encode_packet(0x57, bytes((0, 0x01, 0, 1)) + payload[:10])
    page_over = encode_packet(0x57, bytes((0, 0x32, 0, 1)) + payload[:10])
    short = encode_packet(0x57, b"\x00\x11")
    assert _feed(decoder, [*cut, page_zero, page_over, short]) == []
    counts = decoder.counters
    assert (counts.malformed, counts.bad_pages) == (1, 3)
    assert counts.unparsed == 4
    (epoch,) = _feed(decoder, rawdata_frames(1, encode_record11(_record11(4)), 0, 0))
    assert isinstance(epoch, Epoch) and epoch.discards.unparsed == 4


def test_unknown_types_and_records_are_counted() -> None:
    decoder = DcolDecoder("t")
    event_mark = rawdata_frames(2, b"\x00" * 12, reply=0, rif=0)
    retserial = encode_packet(0x07, b"12345678")
    almanac = encode_packet(0x55, b"\x02\x05" + b"\x00" * 60)
    assert _feed(decoder, [*event_mark, retserial, almanac]) == []
    assert (decoder.counters.unknown_types, decoder.counters.unknown_records) == (1, 2)


# -- record 11 ---------------------------------------------------------------


def _record11(flags: int, lat_rate: float = 0.0) -> PositionRecord11:
    return PositionRecord11(
        lat_deg=0.0, lon_deg=-113.5, alt_m=0.0, clock_offset_m=12.5, freq_offset_hz=-3.5,
        pdop=1.75, lat_rate_rad_per_s=lat_rate, lon_rate_rad_per_s=0.0, alt_rate_mps=-0.5,
        gps_tow_ms=345_600_000, flags=flags, prns=((1, 5), (2, 12), (3, 29), (4, 31)),
    )  # fmt: skip


def test_record11_becomes_an_epoch() -> None:
    decoder = DcolDecoder("t", gps_week=2000)
    rec = _record11(flags=4, lat_rate=1e-6)
    (epoch,) = _feed(decoder, rawdata_frames(1, encode_record11(rec), reply=0, rif=0))
    assert isinstance(epoch, Epoch)
    assert (epoch.lat_deg, epoch.lon_deg, epoch.alt_hae_m) == (0.0, -113.5, 0.0)
    assert (epoch.mode, epoch.status, epoch.satellites_used) == (
        FixMode.FIX_3D, FixStatus.AUTONOMOUS, 4,
    )  # fmt: skip
    assert epoch.dops == Dops(pdop=1.75)
    assert epoch.time_s == GPS_EPOCH_UNIX_S + 2000 * 604_800 + 345_600 - 18
    assert epoch.vel_enu_mps is not None
    east, north, up = epoch.vel_enu_mps
    # meridian radius at the equator: a(1 - e^2) = 6 335 439.327 m
    assert (east, up) == (0.0, -0.5) and math.isclose(north, 6.335439327, rel_tol=1e-9)
    assert epoch.protocol == "dcol"


def test_record11_fix_types() -> None:
    cases = {
        0x00: (FixMode.NO_FIX, FixStatus.UNKNOWN),
        0x02: (FixMode.FIX_2D, FixStatus.AUTONOMOUS),
        0x14: (FixMode.FIX_3D, FixStatus.DGPS),
        0x0D: (FixMode.FIX_3D, FixStatus.RTK_FIXED),
        0x05: (FixMode.FIX_3D, FixStatus.RTK_FLOAT),
    }
    for flags, expected in cases.items():
        (epoch,) = _feed(
            DcolDecoder("t"), rawdata_frames(1, encode_record11(_record11(flags)), 0, 0)
        )
        assert isinstance(epoch, Epoch)
        assert (epoch.mode, epoch.status) == expected, hex(flags)
        assert (epoch.lat_deg is None) == (expected[0] < FixMode.FIX_2D)
        assert epoch.time_s is None  # no week source at all


# -- 0x55 -----------------------------------------------------------------------


EPH = GpsEphemeris(
    prn=31, week=2250, iodc=300, iode=44, tow_s=300_000, toc_s=302_400, toe_s=302_400,
    tgd_s=5.1e-9, af2_s_per_s2=0.0, af1_s_per_s=1.2e-12, af0_s=3.3e-4, crs_m=10.5,
    delta_n_rad_per_s=4.5e-9, m0_rad=-3.0, cuc_rad=1.5e-6, eccentricity=0.004,
    cus_rad=-2.5e-6, sqrt_a_sqrt_m=5153.6, cic_rad=7.4e-8, omega0_rad=2.9, cis_rad=-1.1e-7,
    i0_rad=0.95, crc_m=250.0, omega_rad=-1.9, omega_dot_rad_per_s=-8.1e-9,
    idot_rad_per_s=-3.0e-10, flags=1 | (1 << 1) | (0x2A << 4) | (1 << 10) | (9 << 11),
)  # fmt: skip


def test_ephemeris_semicircles_and_flags() -> None:
    data = encode_gps_ephemeris(EPH)
    assert len(data) == 176
    # Cuc on the wire is in semicircles (Trimble-specific): bytes 76..83 of DATA.
    assert math.isclose(struct.unpack_from(">d", data, 76)[0], 1.5e-6 / math.pi, rel_tol=1e-15)
    assert math.isclose(struct.unpack_from(">d", data, 68)[0], -3.0 / math.pi, rel_tol=1e-15)
    (eph,) = _feed(DcolDecoder("t"), [encode_packet(0x55, data)])
    assert isinstance(eph, GpsEphemeris)
    for field in dataclasses.fields(GpsEphemeris):
        mine, sent = getattr(eph, field.name), getattr(EPH, field.name)
        assert math.isclose(mine, sent, rel_tol=1e-15), field.name
    assert (eph.l2_p_data_flag, eph.l2_codes, eph.health) == (1, 1, 0x2A)
    assert (eph.fit_interval_flag, eph.ura_index) == (1, 9)


def test_short_or_bad_svdata_is_counted() -> None:
    decoder = DcolDecoder("t")
    short_eph = encode_packet(0x55, encode_gps_ephemeris(EPH)[:175])
    bad_prn = encode_packet(0x55, encode_gps_ephemeris(dataclasses.replace(EPH, prn=40)))
    short_ion = encode_packet(0x55, b"\x03" + b"\x00" * 50)
    empty = encode_packet(0x55, b"")
    assert _feed(decoder, [short_eph, bad_prn, short_ion, empty]) == []
    assert decoder.counters.malformed == 4


def test_ion_utc_round_trip_and_leap_seconds() -> None:
    ion = IonUtc(
        alpha=(1e-8, 2e-8, -3e-8, 4e-8), beta=(1e5, 2e5, -3e5, 4e5), a0_s=1e-9,
        a1_s_per_s=2e-15, tot_s=61_440.0, delta_t_ls_s=17.0, delta_t_lsf_s=18.0,
        ion_time_s=12.0, wn_t=200, wn_lsf=201, dn=3,
    )  # fmt: skip
    decoder = DcolDecoder("t", gps_week=1900)
    assert _feed(decoder, [encode_packet(0x55, encode_ion_utc(ion))]) == [ion]
    (epoch,) = _only_measurements(_feed(decoder, _record17_frames(0, tow_ms=0.0)))
    assert epoch.time_s == GPS_EPOCH_UNIX_S + 1900 * 604_800 - 17  # the broadcast offset


# -- GSOF -------------------------------------------------------------------------


def _gsof_stream(flags2: int = 0x00) -> bytes:
    return (
        gsof_position_time(GsofPositionTime(200_000_500, 2310, 9, 0x0F, flags2, 1))
        + gsof_llh(math.radians(53.5), math.radians(-113.25), 670.125)
        + gsof_velocity(GsofVelocity(0x05, 1.5, math.radians(270.0), -0.25, None))
        + gsof_dop(Dops(pdop=2.0, hdop=1.25, vdop=1.5, tdop=1.0))
        + gsof_sigma(GsofSigma(0.75, 1.5, 2.5, 0.125, 3.5, 2.75, 1.25, 33.5, 1.0, 60))
        + gsof_current_time(GsofCurrentTime(200_000_500, 2310, 17, 0x03))
        + bytes((33, 4, 1, 2, 3, 4))  # all-SV brief info: skipped
    )


def test_gsof_records_straddling_shuffled_pages_give_one_epoch() -> None:
    frames = genout_frames(_gsof_stream(), transmission=200, page_bytes=7)
    rng = random.Random(5)
    rng.shuffle(frames)
    decoder = DcolDecoder("t")
    (epoch,) = _feed(decoder, frames)
    assert isinstance(epoch, Epoch)
    assert epoch.time_s == GPS_EPOCH_UNIX_S + 2310 * 604_800 + 200_000.5 - 17
    assert (epoch.mode, epoch.status, epoch.satellites_used) == (
        FixMode.FIX_3D, FixStatus.AUTONOMOUS, 9,
    )  # fmt: skip
    assert epoch.lat_deg is not None and math.isclose(epoch.lat_deg, 53.5, rel_tol=1e-15)
    assert epoch.lon_deg is not None and math.isclose(epoch.lon_deg, -113.25, rel_tol=1e-15)
    assert epoch.alt_hae_m == 670.125
    assert (epoch.speed_mps, epoch.climb_mps) == (1.5, -0.25)
    assert epoch.track_deg is not None and math.isclose(epoch.track_deg, 270.0, abs_tol=1e-4)
    assert epoch.dops == Dops(pdop=2.0, hdop=1.25, vdop=1.5, tdop=1.0)
    assert epoch.sigmas is not None
    s = epoch.sigmas
    assert (s.rms_m, s.lon_m, s.lat_m, s.alt_m) == (0.75, 1.5, 2.5, 3.5)
    assert (s.major_m, s.minor_m, s.orient_deg) == (2.75, 1.25, 33.5)
    assert epoch.protocol == "gsof"
    assert decoder.counters.skipped_gsof_records == 1 and decoder.counters.unparsed == 0


def test_gsof_hand_packed_packet() -> None:
    # Built with struct only (not our encoder): one page, records 1 and 2.
    records = struct.pack(">BBIHBBBB", 1, 10, 1_000, 2000, 5, 0x0C, 0x03, 0)
    records += struct.pack(">BBddd", 2, 24, 0.5, -1.0, 10.0)
    data = bytes((1, 0, 0)) + records
    frame = (
        bytes((2, 0, 0x40, len(data))) + data + bytes(((0x40 + len(data) + sum(data)) & 0xFF, 3))
    )
    (epoch,) = _feed(DcolDecoder("t"), [frame])
    assert isinstance(epoch, Epoch)
    assert (epoch.mode, epoch.status) == (FixMode.FIX_3D, FixStatus.RTK_FLOAT)
    assert epoch.lat_deg == math.degrees(0.5) and epoch.lon_deg == math.degrees(-1.0)
    assert epoch.time_s == GPS_EPOCH_UNIX_S + 2000 * 604_800 + 1 - 18


def test_gsof_ecef_position_without_llh() -> None:
    lat, lon, h = math.radians(-33.75), math.radians(151.125), 45.5
    a, e2 = 6_378_137.0, 6.694_379_990_14e-3  # WGS-84; forward transform in closed form
    n = a / math.sqrt(1 - e2 * math.sin(lat) ** 2)
    xyz = (
        (n + h) * math.cos(lat) * math.cos(lon),
        (n + h) * math.cos(lat) * math.sin(lon),
        (n * (1 - e2) + h) * math.sin(lat),
    )
    stream = gsof_position_time(GsofPositionTime(0, 2000, 6, 0x0C, 0, 0)) + gsof_ecef(*xyz)
    (epoch,) = _feed(DcolDecoder("t"), genout_frames(stream, 3))
    assert isinstance(epoch, Epoch) and epoch.lat_deg is not None and epoch.lon_deg is not None
    assert math.isclose(epoch.lat_deg, -33.75, abs_tol=1e-9)
    assert math.isclose(epoch.lon_deg, 151.125, abs_tol=1e-9)
    assert epoch.alt_hae_m is not None and math.isclose(epoch.alt_hae_m, 45.5, abs_tol=1e-4)


def test_gsof_status_flags() -> None:
    for flags2, expected in {
        0x07: FixStatus.RTK_FIXED, 0x03: FixStatus.RTK_FLOAT, 0x01: FixStatus.DGPS,
        0x04: FixStatus.DGPS, 0x00: FixStatus.AUTONOMOUS,
    }.items():  # fmt: skip
        (epoch,) = _feed(DcolDecoder("t"), genout_frames(_gsof_stream(flags2), 0))
        assert isinstance(epoch, Epoch) and epoch.status == expected, hex(flags2)


def test_gsof_truncated_record_is_counted() -> None:
    stream = _gsof_stream()[:-20]  # cuts record 16 and the SV record
    decoder = DcolDecoder("t")
    (epoch,) = _feed(decoder, genout_frames(stream, 0))
    assert isinstance(epoch, Epoch) and decoder.counters.malformed == 1


# -- GPS week -------------------------------------------------------------------


def test_week_sources_and_rollover() -> None:
    near_end = _record17_frames(0, tow_ms=604_799_000.0)
    after = _record17_frames(1, tow_ms=1_000.0)
    nothing = DcolDecoder("t")
    (e,) = _only_measurements(_feed(nothing, near_end))
    assert (e.gps_week, e.time_s) == (None, None)
    configured = DcolDecoder("t", gps_week=2000)
    weeks = [e.gps_week for e in _only_measurements(_feed(configured, near_end + after))]
    assert weeks == [2000, 2001]
    host = DcolDecoder("t")  # host clock 2 s into week 2100 -> TOW 604799 is week 2099
    rx_time_s = GPS_EPOCH_UNIX_S + 2100 * 604_800 + 2 - 18
    (e,) = _only_measurements(_feed(host, near_end, rx_time_s=rx_time_s))
    assert e.gps_week == 2099
    receiver = DcolDecoder("t", gps_week=1000)  # GSOF 16 overrides the configured week
    _feed(receiver, genout_frames(gsof_current_time(GsofCurrentTime(5_000, 2200, 18, 3)), 0))
    (e,) = _only_measurements(_feed(receiver, after))
    assert e.gps_week == 2200


# -- robustness (hypothesis) --------------------------------------------------


@HYPOTHESIS
@given(st.lists(st.tuples(st.integers(0, 255), st.binary(max_size=255)), max_size=40))
def test_decoder_never_raises_on_garbage(packets: list[tuple[int, bytes]]) -> None:
    decoder = DcolDecoder("t")
    for kind, data in packets:
        for packet_type in (kind, 0x57, 0x40, 0x55):
            decoder.feed(0, packet_type, data, None)
    assert decoder.counters.packets == 4 * len(packets)


_f32 = st.floats(-1e4, 1e4, width=32, allow_nan=False)
_sv_strategy = st.builds(
    lambda prn, l1, l2, rng_m, phase, dop, delta, snr: SvMeasurement(
        prn=prn,
        flags1=(0x40 | 0x10 if l1 else 0) | (0x01 | 0x20 if l2 and l1 else 0),
        flags2=0x06,
        elevation_deg=45,
        azimuth_deg=-90,
        l1_snr_db=snr if l1 else None,
        l1_pseudorange_m=rng_m if l1 else None,
        l1_phase_cycles=phase if l1 else None,
        l1_doppler_hz=dop if l1 else None,
        l2_snr_db=snr if l2 and l1 else None,
        l2_phase_cycles=-phase if l2 and l1 else None,
        l2_pseudorange_m=rng_m + delta if l2 and l1 else None,
    ),
    st.integers(1, 32),
    st.booleans(),
    st.booleans(),
    st.sampled_from([2.0e7, 2.1e7 + 0.5, 2.5e7 - 0.25]),  # ranges where rng + f32 is exact
    st.floats(-2e8, 2e8, allow_nan=False),
    _f32,
    st.sampled_from([-4.5, 0.0, 2.25, 7.125]),
    st.integers(0, 255).map(lambda q: q / 4.0),
)


@HYPOTHESIS
@given(
    st.lists(_sv_strategy, max_size=12),
    st.floats(0.0, 604_799_999.0),
    st.integers(0, 255),
    st.integers(10, 244),
    st.randoms(use_true_random=False),
)
def test_record17_round_trip_through_shuffled_pages(
    svs: list[SvMeasurement], tow_ms: float, reply: int, page_bytes: int, rng: random.Random
) -> None:
    payload = encode_record17(tow_ms, 0.0, svs)
    frames = rawdata_frames(
        0, payload, reply=reply, rif=1, page_bytes=max(page_bytes, -(-len(payload) // 15))
    )
    rng.shuffle(frames)
    cut = rng.randrange(len(frames) + 1)  # a false STX (and junk) between two frames
    noisy = b"".join([*frames[:cut], b"\x02\x00\x57\x10\x03", *frames[cut:]])
    parsed, skipped = split_frames(noisy)
    assert skipped == 5
    decoder = DcolDecoder("t")
    out: list[object] = []
    for status, kind, data in parsed:
        out += decoder.feed(status, kind, data, None)
    (epoch,) = _only_measurements(out)
    assert epoch.measurements == tuple(svs) and epoch.receive_tow_s == tow_ms / 1000.0


_finite = st.floats(-1e6, 1e6, allow_nan=False, allow_subnormal=False)


@HYPOTHESIS
@given(
    st.lists(_finite, min_size=19, max_size=19),
    st.integers(1, 32),
    st.integers(0, 0xFFFF),
    st.integers(0, 2**32 - 1),
)
def test_ephemeris_round_trip(values: list[float], prn: int, week: int, flags: int) -> None:
    names = [f.name for f in dataclasses.fields(GpsEphemeris)][7:26]
    eph = GpsEphemeris(
        prn=prn, week=week, iodc=week & 0x3FF, iode=week & 0xFF, tow_s=-5, toc_s=7200,
        toe_s=2**32 - 1, flags=flags, **dict(zip(names, values, strict=True)),
    )  # fmt: skip
    (decoded,) = _feed(DcolDecoder("t"), [encode_packet(0x55, encode_gps_ephemeris(eph))])
    assert isinstance(decoded, GpsEphemeris)
    for name in names:
        assert math.isclose(getattr(decoded, name), getattr(eph, name), rel_tol=4e-16, abs_tol=0)
    assert dataclasses.replace(decoded, **{n: getattr(eph, n) for n in names}) == eph


@HYPOTHESIS
@given(st.integers(1, 60), st.integers(0, 255), st.randoms(use_true_random=False))
def test_gsof_round_trip_any_paging(page_bytes: int, transmission: int, rng: random.Random) -> None:
    frames = genout_frames(_gsof_stream(0x07), transmission, page_bytes=page_bytes)
    rng.shuffle(frames)
    if len(frames) > 1:  # a duplicate page somewhere
        frames.insert(rng.randrange(len(frames)), frames[rng.randrange(len(frames))])
    decoder = DcolDecoder("t")
    (epoch,) = _feed(decoder, frames)
    assert isinstance(epoch, Epoch)
    assert (epoch.status, epoch.satellites_used, epoch.alt_hae_m) == (
        FixStatus.RTK_FIXED, 9, 670.125,
    )  # fmt: skip
    assert epoch.sigmas is not None and epoch.sigmas.orient_deg == 33.5
    assert decoder.counters.duplicate_pages == (1 if len(frames) > 2 else 0)
