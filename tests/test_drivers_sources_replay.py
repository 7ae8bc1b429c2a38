"""Replay of gpsd logs, plain captures and our recordings through the byte-source interface.

Pacing is checked through an injected clock that records the waits it is asked for, so the
tests neither sleep nor depend on timing.
"""

from __future__ import annotations

import datetime as dt
import itertools
import math
from pathlib import Path

import pytest
from conftest import StepClock

from markovgps.core.errors import EndOfSourceError
from markovgps.drivers.recording import RecordingWriter
from markovgps.drivers.sources import Chunk, open_source
from markovgps.drivers.sources.replay import LOOP_GAP_S, ReplaySource
from markovgps.drivers.sources.uri import ReplaySettings


def play(source: ReplaySource, limit: int = 100_000) -> list[Chunk]:
    chunks: list[Chunk] = []
    with source:
        for _ in range(limit):
            try:
                chunk = source.read(10.0)
            except EndOfSourceError:
                return chunks
            if chunk is not None:
                chunks.append(chunk)
    raise AssertionError("replay did not end")


def _header_and_body(path: Path) -> tuple[bytes, bytes]:
    data = path.read_bytes()
    lines = data.splitlines(keepends=True)
    n = 0
    while n < len(lines) and lines[n].startswith(b"#"):
        n += 1
    header = b"".join(lines[:n])
    return header, data[len(header) :]


def test_gpsd_log_header_is_parsed_and_body_delivered_line_by_line(gpsd_testdata: Path) -> None:
    path = gpsd_testdata / "trimble" / "nmea-rtk.log"
    _, body = _header_and_body(path)
    clock = StepClock()
    source = ReplaySource(ReplaySettings(str(path), speed=math.inf, chunk_bytes=64), clock)
    chunks = play(source)
    assert source.kind == "gpsd-log" and source.date_hint == dt.date(2020, 3, 18)
    assert source.log_header is not None and source.log_header.fields["Chipset"] == "Trimble"
    assert b"".join(c.data for c in chunks) == body
    assert all(len(c.data) <= 64 for c in chunks)
    assert all(c.data.endswith(b"\n") or len(c.data) == 64 for c in chunks[:-1])
    assert clock.waits == []  # speed=inf never waits
    day_s = dt.datetime(2020, 3, 18, tzinfo=dt.UTC).timestamp()
    assert chunks[0].rx_time_s == pytest.approx(day_s + len(chunks[0].data) / 480.0)
    assert chunks[-1].rx_time_s == pytest.approx(day_s + len(body) / 480.0)
    assert not source.live


def test_byte_rate_pacing_scales_with_speed(gpsd_testdata: Path) -> None:
    path = gpsd_testdata / "nmea" / "garmin17n.log"
    _, body = _header_and_body(path)
    for speed in (1.0, 4.0):
        clock = StepClock()
        play(ReplaySource(ReplaySettings(str(path), speed=speed, rate_bytes_per_s=960.0), clock))
        assert sum(clock.waits) == pytest.approx(len(body) / 960.0 / speed)
        assert all(w <= 10.0 for w in clock.waits)


def test_binary_tsip_log_and_plain_capture(gpsd_testdata: Path, tmp_path: Path) -> None:
    path = gpsd_testdata / "trimble" / "trimble-lassen_iq.log"
    _, body = _header_and_body(path)
    chunks = play(ReplaySource(ReplaySettings(str(path), speed=math.inf), StepClock()))
    assert b"".join(c.data for c in chunks) == body
    capture = tmp_path / "capture.bin"
    capture.write_bytes(body)
    source = ReplaySource(ReplaySettings(str(capture), speed=math.inf), StepClock())
    assert b"".join(c.data for c in play(source)) == body
    assert source.kind == "capture" and source.date_hint is None
    keyless = tmp_path / "keyless.log"
    keyless.write_bytes(b"# recorded on the roof\n#\n" + body)
    source = ReplaySource(ReplaySettings(str(keyless), speed=math.inf), StepClock())
    assert b"".join(c.data for c in play(source)) == body  # comment lines are not data
    assert source.kind == "gpsd-log"
    assert source.log_header is not None and source.log_header.fields == {}


def test_delay_cookie_cuts_pieces_like_gpsfake(gpsd_testdata: Path) -> None:
    path = gpsd_testdata / "nmea" / "tcp-torture.log"
    _, body = _header_and_body(path)
    clock = StepClock()
    chunks = play(ReplaySource(ReplaySettings(str(path)), clock))
    assert b"".join(c.data for c in chunks) == body.replace(b"|", b"")
    assert [c.data for c in chunks][:3] == [body[: body.index(b"|")], b"19322", b"1.00,"]
    assert clock.waits == pytest.approx([0.01] * len(chunks))


def _recording(tmp_path: Path) -> tuple[Path, list[Chunk]]:
    chunks = [Chunk(b"$GPGGA,%d*00\r\n" % k, 1_700_000_000.0 + 0.25 * k) for k in range(9)]
    path = tmp_path / "r.mgrec"
    writer = RecordingWriter(path, "serial:/dev/ttyUSB0", live=True)
    for c in chunks:
        writer.write(c)
    writer.close()
    return path, chunks


def test_recording_replays_with_its_receive_times(tmp_path: Path) -> None:
    path, chunks = _recording(tmp_path)
    clock = StepClock()
    source = ReplaySource(ReplaySettings(str(path), speed=2.0), clock)
    assert play(source) == chunks
    assert source.kind == "recording" and source.recording_header is not None
    assert sum(clock.waits) == pytest.approx((chunks[-1].rx_time_s - chunks[0].rx_time_s) / 2)


def test_loops_keep_receive_times_increasing(tmp_path: Path) -> None:
    path, chunks = _recording(tmp_path)
    clock = StepClock()
    source = ReplaySource(ReplaySettings(str(path), speed=1.0, loop=3), clock)
    got = play(source)
    assert [c.data for c in got] == [c.data for c in chunks] * 3
    times = [c.rx_time_s for c in got]
    assert all(b > a for a, b in itertools.pairwise(times))
    span_s = chunks[-1].rx_time_s - chunks[0].rx_time_s
    assert got[9].rx_time_s == pytest.approx(chunks[0].rx_time_s + span_s + LOOP_GAP_S)
    assert sum(clock.waits) == pytest.approx(3 * span_s + 2 * LOOP_GAP_S)
    assert source.passes == 3


def test_loop_forever_and_torn_recording(tmp_path: Path) -> None:
    path, chunks = _recording(tmp_path)
    path.write_bytes(path.read_bytes()[:-5])  # torn in the last record
    source = ReplaySource(ReplaySettings(str(path), speed=math.inf, loop=None), StepClock())
    with source:
        got = [source.read(1.0) for _ in range(40)]
    assert [c.data for c in got if c] == [c.data for c in chunks[:-1]] * 5 + [
        c.data for c in chunks[:-1][:40 - 5 * 8]
    ]  # fmt: skip
    assert source.torn_bytes > 0


def test_open_source_with_a_relative_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path, chunks = _recording(tmp_path)
    monkeypatch.chdir(tmp_path)
    source = open_source(f"replay:{path.name}?speed=inf")
    assert isinstance(source, ReplaySource)
    with source:
        assert source.read(1.0) == chunks[0]
    with pytest.raises(EndOfSourceError):
        source.read(1.0)  # closed
