"""Property tests (seeded, bounded): random splits and corruptions of recorded logs.

The framer/decoder must never raise, must give the same result however the bytes are
chunked, and must keep its buffer under MAX_BUFFER_BYTES whatever arrives.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from markovgps.drivers.decoder import StreamDecoder
from markovgps.drivers.epoch import Epoch, FixMode
from markovgps.drivers.framing import MAX_BUFFER_BYTES, Framer
from markovgps.drivers.gpsd_log import read_gpsd_log

LOGS = (
    "trimble/nmea-rtk.log",
    "trimble/trimble-lassen_iq.log",
    "trimble/trimble-res720.log",
    "trimble/trimble-smt-360.log",
    "nmea/isync.log",
    "nmea/ublox-8.log",
)
FUZZ = settings(
    derandomize=True,
    max_examples=20,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
MEGABYTE = 1 << 20
BODY_BYTES = 12_000  # the first part of each log keeps an example fast


@cache
def body_of(root: Path, name: str) -> bytes:
    return read_gpsd_log(root / name).body[:BODY_BYTES]


def chunks(data: bytes, sizes: list[int]) -> list[bytes]:
    out, pos, i = [], 0, 0
    while pos < len(data):
        size = sizes[i % len(sizes)]
        out.append(data[pos : pos + size])
        pos += size
        i += 1
    return out


def decode(pieces: list[bytes]) -> tuple[list[object], StreamDecoder]:
    decoder = StreamDecoder("fuzz")
    reports: list[object] = []
    for piece in pieces:
        reports.extend(decoder.feed(piece))
        assert decoder.framer.buffered_bytes <= MAX_BUFFER_BYTES
    reports.extend(decoder.flush())
    return reports, decoder


@FUZZ
@given(
    log=st.sampled_from(LOGS),
    sizes=st.lists(st.integers(min_value=1, max_value=700), min_size=1, max_size=50),
)
def test_any_chunking_gives_the_same_reports(
    gpsd_testdata: Path, log: str, sizes: list[int]
) -> None:
    body = body_of(gpsd_testdata, log)
    whole, _ = decode([body])
    split, decoder = decode(chunks(body, sizes))
    assert split == whole
    assert decoder.counters.bytes_in == len(body)


mutation = st.tuples(
    st.floats(min_value=0.0, max_value=1.0, exclude_max=True),
    st.sampled_from(("flip", "insert", "delete", "dle", "stx")),
    st.integers(min_value=0, max_value=255),
)


def mutate(body: bytes, edits: list[tuple[float, str, int]]) -> bytes:
    data = bytearray(body)
    for where, kind, value in edits:
        if not data:
            break
        pos = int(where * len(data))
        if kind == "flip":
            data[pos] ^= value or 1
        elif kind == "insert":
            data[pos:pos] = bytes([value])
        elif kind == "delete":
            del data[pos]
        elif kind == "dle":
            data[pos:pos] = b"\x10" * (value + 1)
        else:
            data[pos:pos] = bytes([0x02, 0, value, value])
    return bytes(data)


@FUZZ
@given(
    log=st.sampled_from(LOGS),
    edits=st.lists(mutation, min_size=1, max_size=40),
    sizes=st.lists(st.integers(min_value=1, max_value=300), min_size=1, max_size=20),
)
def test_corrupted_logs_never_raise_and_stay_bounded(
    gpsd_testdata: Path, log: str, edits: list[tuple[float, str, int]], sizes: list[int]
) -> None:
    data = mutate(body_of(gpsd_testdata, log), edits)
    reports, decoder = decode(chunks(data, sizes))
    counters = decoder.counters
    assert counters.bytes_in == len(data)
    assert counters.bytes_discarded <= len(data)
    for report in reports:
        if isinstance(report, Epoch) and report.mode >= FixMode.FIX_2D:
            assert report.lat_deg is not None and -90.0 <= report.lat_deg <= 90.0


@FUZZ
@given(junk=st.binary(min_size=1, max_size=4000), sizes=st.lists(st.integers(1, 500), min_size=1))
def test_random_bytes_never_raise(junk: bytes, sizes: list[int]) -> None:
    framer = Framer()
    total = 0
    for piece in chunks(junk, sizes):
        for frame in framer.feed(piece):
            assert frame.raw in junk
            total += len(frame.raw)
        assert framer.buffered_bytes <= MAX_BUFFER_BYTES
    for frame in framer.flush():
        total += len(frame.raw)
    assert framer.stats.bytes_discarded + total == len(junk)  # every byte is accounted for


BOUNDED = settings(derandomize=True, max_examples=3, deadline=None)


@BOUNDED
@given(
    alphabet=st.sampled_from((b"$GPGGA,12.5", b"#comment ", b"\x02\x00", b"$", b"A!")),
    piece=st.integers(min_value=1000, max_value=70_000),
)
def test_a_megabyte_without_line_ends_keeps_the_buffer_small(alphabet: bytes, piece: int) -> None:
    junk = (alphabet * (MEGABYTE // len(alphabet) + 1))[:MEGABYTE]
    framer = Framer()
    for chunk in chunks(b"\n" + junk, [piece]):
        framer.feed(chunk)
        assert framer.buffered_bytes <= MAX_BUFFER_BYTES


@BOUNDED
@given(
    pattern=st.sampled_from((b"\x10", b"\x10\x10\x55", b"\x10\x8f", b"\x10\x8f\x10\x10")),
    piece=st.integers(min_value=1000, max_value=70_000),
)
def test_an_endless_dle_run_keeps_the_buffer_small(pattern: bytes, piece: int) -> None:
    junk = (pattern * (MEGABYTE // len(pattern) + 1))[:MEGABYTE]
    framer = Framer()
    for chunk in chunks(junk, [piece]):
        framer.feed(chunk)
        assert framer.buffered_bytes <= MAX_BUFFER_BYTES
    assert framer.stats.bytes_discarded >= MEGABYTE - MAX_BUFFER_BYTES
