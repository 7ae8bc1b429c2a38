"""The byte-stream demultiplexer: NMEA, TSIP v0/v1, DCOL, link bytes and comments in one stream."""

from __future__ import annotations

import struct
from functools import reduce
from operator import xor

from markovgps.drivers.decoder import LinkEvent, StreamDecoder
from markovgps.drivers.framing import DLE, ETX, MAX_BUFFER_BYTES, Frame, Framer


def nmea(body: str, ending: bytes = b"\r\n") -> bytes:
    checksum = reduce(xor, body.encode(), 0)
    return f"${body}*{checksum:02X}".encode() + ending


def tsip(packet: bytes) -> bytes:
    """DLE id data DLE ETX with DLE stuffing (``packet`` = id + data)."""
    return bytes([DLE]) + packet.replace(b"\x10", b"\x10\x10") + bytes([DLE, ETX])


def tsip1(packet_id: int, subid: int, data: bytes, mode: int = 2) -> bytes:
    body = bytes([packet_id, subid]) + struct.pack(">H", len(data) + 2) + bytes([mode]) + data
    return tsip(body + bytes([reduce(xor, body, 0)]))


def dcol(packet_type: int, data: bytes, status: int = 0) -> bytes:
    checksum = (status + packet_type + len(data) + sum(data)) & 0xFF
    return bytes([0x02, status, packet_type, len(data)]) + data + bytes([checksum, 0x03])


GGA = nmea("GPGGA,123519,4807.038,N,01131.324,E,1,08,0.9,545.4,M,46.9,M,,")
RMC = nmea("GPRMC,123519,A,4807.038,N,01131.324,E,022.4,084.4,230394,003.1,W", b"\n")
# 0x41 GPS time whose bytes contain DLEs (time of week 16.0 s = 0x41800000, week 0x1010)
TSIP_41 = bytes([0x41]) + struct.pack(">fHf", 16.0, 0x1010, 18.0)
TSIP_A100 = tsip1(0xA1, 0x00, bytes(range(32)))
DCOL_40 = dcol(0x40, bytes([1, 0, 0]) + b"\x01\x0a" + bytes(10))


def protocols(frames: list[Frame]) -> list[str]:
    return [f.protocol for f in frames]


def test_nmea_with_crlf_lf_and_crcrlf_line_ends() -> None:
    crcrlf = nmea("GPGSA,A,3,01,02,03,04,,,,,,,,,2.0,1.0,1.5", b"\r\r\n")
    framer = Framer()
    frames = framer.feed(GGA + RMC + crcrlf)
    assert [f.raw for f in frames] == [GGA, RMC, crcrlf]
    assert frames[0].payload == GGA[1:-5]
    assert framer.stats.bytes_discarded == 0


def test_every_split_of_a_mixed_stream_gives_the_same_frames() -> None:
    stream = GGA + tsip(TSIP_41) + b"\x06" + DCOL_40 + TSIP_A100 + RMC
    whole = Framer().feed(stream)
    assert protocols(whole) == ["nmea", "tsip", "link", "dcol", "tsip1", "nmea"]
    for cut in range(1, len(stream)):
        framer = Framer()
        frames = framer.feed(stream[:cut], 1.0) + framer.feed(stream[cut:], 2.0)
        assert [(f.protocol, f.raw, f.payload) for f in frames] == [
            (f.protocol, f.raw, f.payload) for f in whole
        ], cut
        assert framer.stats.bytes_discarded == 0
        assert frames[-1].rx_time_s == 2.0  # the time of the chunk holding the last byte


def test_garbage_is_counted_and_skipped() -> None:
    framer = Framer()
    frames = framer.feed(b"xyz" + GGA + b"\x00\x01\xff" + RMC)
    assert [f.raw for f in frames] == [GGA, RMC]
    assert framer.stats.bytes_discarded == 6


def test_bad_checksum_is_counted_and_the_line_dropped() -> None:
    bad = GGA.replace(b"545.4", b"545.5")
    framer = Framer()
    assert [f.raw for f in framer.feed(bad + RMC)] == [RMC]
    assert framer.stats.bad_checksums == 1
    assert framer.stats.bytes_discarded == len(bad)


def test_truncated_sentence_followed_by_another_is_dropped() -> None:
    framer = Framer()
    assert [f.raw for f in framer.feed(b"$GPGGA,1235" + RMC)] == [RMC]
    assert framer.stats.bytes_discarded == len(b"$GPGGA,1235")


def test_line_without_checksum_is_not_a_sentence() -> None:
    framer = Framer()
    assert framer.feed(b"$GPGGA,123519,4807.038,N\r\n" + RMC)[0].raw == RMC


def test_tsip_is_unstuffed_and_ends_at_an_odd_dle_run() -> None:
    packet = bytes([0x46, 0x10, 0x10])  # health, both bytes DLE: ends in DLE DLE DLE DLE DLE ETX
    raw = tsip(packet)
    assert raw.endswith(b"\x10\x10\x10\x10\x10\x03")
    frames = Framer().feed(raw + tsip(TSIP_41))
    assert [f.payload for f in frames] == [packet, TSIP_41]
    assert frames[1].raw == tsip(TSIP_41)


def test_tsip_with_unknown_id_or_wrong_length_is_rejected() -> None:
    framer = Framer()
    frames = framer.feed(tsip(bytes([0x41, 1, 2, 3])) + tsip(bytes([0x01, 0, 0])) + GGA)
    assert protocols(frames) == ["nmea"]
    assert framer.stats.bytes_discarded > 0


def test_tsip1_checksum_is_checked() -> None:
    good = TSIP_A100
    bad = good[:-3] + bytes([good[-3] ^ 0x01]) + good[-2:]
    framer = Framer()
    frames = framer.feed(bad + good)
    assert protocols(frames) == ["tsip1"]
    assert frames[0].payload[:2] == b"\xa1\x00"
    assert framer.stats.bad_checksums == 1


def test_dcol_bad_checksum_is_counted_and_a_packet_behind_a_false_stx_is_found() -> None:
    corrupted = DCOL_40[:-2] + bytes([DCOL_40[-2] ^ 0xFF]) + DCOL_40[-1:]
    framer = Framer()
    frames = framer.feed(corrupted + b"\x02" + DCOL_40 + GGA + bytes(300))
    assert protocols(frames) == ["dcol", "nmea"]
    assert frames[0].payload == DCOL_40[1:-2]
    assert framer.stats.bad_checksums == 1


def test_link_bytes_between_packets_are_events_not_garbage() -> None:
    framer = Framer()
    frames = framer.feed(b"\x06" + DCOL_40 + b"\x15\x05")
    assert protocols(frames) == ["link", "dcol", "link", "link"]
    assert [f.raw for f in frames if f.protocol == "link"] == [b"\x06", b"\x15", b"\x05"]
    assert framer.stats.bytes_discarded == 0


def test_comment_lines_at_line_start_only() -> None:
    framer = Framer()
    frames = framer.feed(b"# Date: 2020-03-18\n" + GGA + b"# note\r\n" + b"x#y\n")
    assert protocols(frames) == ["comment", "nmea", "comment"]
    assert frames[0].payload == b" Date: 2020-03-18"


def test_flush_discards_an_incomplete_frame() -> None:
    framer = Framer()
    assert framer.feed(GGA[:-4]) == []
    assert framer.buffered_bytes == len(GGA) - 4
    assert framer.flush() == []
    assert framer.buffered_bytes == 0
    assert framer.stats.bytes_discarded == len(GGA) - 4


def test_buffer_stays_bounded_for_a_long_line_and_a_dle_run() -> None:
    for junk in (
        b"$" + b"A" * 1_000_000,
        b"\x10" * 1_000_000,
        b"\x10\x41" + b"\x10\x10\x55" * 300_000,
    ):
        framer = Framer()
        for start in range(0, len(junk), 65_536):
            framer.feed(junk[start : start + 65_536])
            assert framer.buffered_bytes <= MAX_BUFFER_BYTES
        assert [f.raw for f in framer.feed(b"\r\n" + GGA)] == [GGA]
        assert framer.stats.bytes_discarded >= len(junk) - MAX_BUFFER_BYTES


def test_decoder_hands_every_frame_to_on_frame_before_decoding() -> None:
    decoder = StreamDecoder("t")
    seen: list[bytes] = []
    decoder.on_frame = lambda frame: seen.append(frame.raw)
    decoder.feed(GGA + tsip(TSIP_41) + RMC)
    assert seen == [GGA, tsip(TSIP_41), RMC]


def test_decoder_reports_link_bytes_as_link_events() -> None:
    decoder = StreamDecoder("t")
    reports = decoder.feed(b"\x06" + DCOL_40 + b"\x15", 5.0)
    events = [r for r in reports if isinstance(r, LinkEvent)]
    assert events == [LinkEvent("t", "ACK", 5.0), LinkEvent("t", "NAK", 5.0)]
    assert decoder.counters.link_events == 2
