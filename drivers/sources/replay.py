"""Replay a file as if its bytes arrived from a receiver (``replay:PATH``).

Three kinds of file, told apart by their first bytes:

* **our recordings** (:mod:`markovgps.drivers.recording`): chunks are delivered exactly as
  they were recorded, with their recorded receive times, paced by the gaps between those times
  divided by ``speed``;
* **gpsd logs** (leading ``#`` header lines, then raw bytes): the header is parsed
  (``log_header``, by :func:`~markovgps.drivers.gpsd_log.parse_log_header`; ``date_hint``,
  the ``# Date:`` value, which gpsd uses to seed the century and GPS week rollovers) and not
  delivered; the body is cut after each line end (LF) or every ``chunk_bytes`` bytes, so NMEA
  arrives one sentence per chunk as gpsfake feeds it, and paced at ``rate_bytes_per_s *
  speed`` since the file has no receive times. A ``# Delay-Cookie: C SECONDS`` header cuts the
  body on the character C instead (C is dropped) and paces one piece per SECONDS, as gpsfake
  does;
* **plain captures** (anything else): like a gpsd log without a header.

A gzip-compressed file (told by its first two bytes) is replayed as its content. An RTKLIB
solution file (``.pos``) is a plain capture whose lines the stream decoder recognises.

Receive times of files without them are synthetic: the ``# Date:`` day at 00:00 UTC (or 0.0)
plus the bytes delivered so far divided by ``rate_bytes_per_s``. With ``loop`` > 1 (or
forever) every pass continues the receive-time clock (recordings: plus one second between
passes), so times never run backwards. After the last pass ``read`` raises
:class:`~markovgps.core.errors.EndOfSourceError`. Replays are not live; ``write`` discards.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import logging
import math
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

from markovgps.core.errors import DeviceError, EndOfSourceError, ProtocolError

from ..gpsd_log import LogHeader, parse_log_header
from ..recording import RecordingHeader, RecordingReader, looks_like_recording
from ..session_files import open_session_file, read_head
from .base import PTY_LINE, ByteSource, Chunk, Clock, MonotonicClock, due_now
from .uri import LineSettings, ReplaySettings

log = logging.getLogger(__name__)

LOOP_GAP_S = 1.0  # receive-time gap inserted between passes of a recording
_HEADER_SCAN_BYTES = 1 << 16
_BLOCK_BYTES = 1 << 16


class ReplaySource(ByteSource):
    """A file replayed through the byte-source interface; see the module docstring."""

    def __init__(
        self, settings: ReplaySettings, clock: Clock | None = None, name: str | None = None
    ) -> None:
        self._settings = settings
        self._clock = clock or MonotonicClock()
        self._name = name or settings.path
        self._file: BinaryIO | None = None
        self._items: Iterator[tuple[Chunk, float]] | None = None
        self._pending: tuple[Chunk, float] | None = None
        self._due_s = 0.0
        self.kind = ""  # "recording", "gpsd-log" or "capture", known after open()
        self.log_header: LogHeader | None = None  # a gpsd log's, known after open()
        self.recording_header: RecordingHeader | None = None
        self.passes = 0
        self.torn_bytes = 0
        self.skipped_bytes = 0
        self._sizes: dict[str, int] = {}  # stored (compressed) size of each file
        self._bytes_before = 0  # stored bytes of the files before the open one, this pass

    @property
    def path(self) -> str:
        return self._name

    @property
    def live(self) -> bool:
        return False

    @property
    def serial_line(self) -> LineSettings:
        return PTY_LINE

    @property
    def fraction_done(self) -> float | None:
        """The share of the replay delivered so far (0..1), from the position in the stored
        file(s); None for a replay that loops forever or before :meth:`open`."""
        loop = self._settings.loop
        total = sum(self._sizes.values())
        if loop is None or total == 0:
            return None
        position = self._bytes_before
        if self._file is not None:
            raw = getattr(self._file, "fileobj", None) or self._file  # a gzip file's own file
            with contextlib.suppress(OSError, ValueError):  # closed under us
                position += raw.tell()
        return min(1.0, (self.passes + min(1.0, position / total)) / loop)

    @property
    def date_hint(self) -> dt.date | None:
        """A gpsd log's ``# Date:`` header as a date (known after :meth:`open`)."""
        return None if self.log_header is None else self.log_header.date_hint

    def open(self) -> None:
        path = Path(self._settings.path)
        try:
            head = read_head(path, _HEADER_SCAN_BYTES)
        except OSError as err:
            raise DeviceError(f"replay {path}: {err}") from err
        if self._settings.more_paths:
            _check_parts(self._settings.paths)
        if looks_like_recording(head):
            self.kind = "recording"
        elif head.startswith(b"#"):
            self.kind = "gpsd-log"
            self.log_header = parse_log_header(head)
        else:
            self.kind = "capture"
        self._sizes = {}
        for part in self._settings.paths:
            try:
                self._sizes[part] = Path(part).stat().st_size
            except OSError:
                self._sizes[part] = 0
        self._clock.reset()
        self.passes = 0
        self._items = self._all_passes()
        self._pending = None
        self._due_s = self._clock.now_s()
        log.info("replaying %s (%s) at speed %g", path, self.kind, self._settings.speed)

    def close(self) -> None:
        self._clock.interrupt()
        self._items = None
        if self._file is not None:
            self._file.close()
            self._file = None

    def write(self, data: bytes) -> None:
        log.debug("%s: replay ignores %d written bytes", self._name, len(data))

    def read(self, timeout_s: float) -> Chunk | None:
        if self._items is None:
            raise EndOfSourceError(f"{self._name}: closed")
        if self._pending is None:
            try:
                item = next(self._items, None)
            except ValueError as err:  # the file was closed under us by close()
                raise EndOfSourceError(f"{self._name}: closed") from err
            if item is None:
                self.close()
                raise EndOfSourceError(f"{self._name}: end of replay after {self.passes} pass(es)")
            chunk, delay_s = item
            if not math.isinf(self._settings.speed):
                self._due_s += delay_s / self._settings.speed
            self._pending = (chunk, self._due_s)
        chunk, due_s = self._pending
        if not due_now(self._clock, due_s, timeout_s):
            return None
        self._pending = None
        return chunk

    # -- one pass over the file: (chunk, delay before it in recorded seconds) -----------------

    def _all_passes(self) -> Iterator[tuple[Chunk, float]]:
        offset_s = 0.0
        recording = self.kind == "recording"
        while self._settings.loop is None or self.passes < self._settings.loop:
            first: tuple[float, float] | None = None  # (rx time, delay) of the pass's first chunk
            last_rx_s = 0.0
            passes = self._recording_pass if recording else self._bytes_pass
            for chunk, delay_s in passes(LOOP_GAP_S if self.passes else 0.0):
                if first is None:
                    first = (chunk.rx_time_s, delay_s)
                last_rx_s = chunk.rx_time_s
                yield Chunk(chunk.data, chunk.rx_time_s + offset_s), delay_s
            self.passes += 1
            if first is None:
                return  # an empty file: nothing to loop
            offset_s += last_rx_s - first[0] + (LOOP_GAP_S if recording else first[1])

    def _recording_pass(self, first_delay_s: float) -> Iterator[tuple[Chunk, float]]:
        previous_s: float | None = None
        torn_bytes = skipped_bytes = 0
        for path in self._settings.paths:  # a rotated recording's parts, one after the other
            f = self._open_file(path)
            try:
                reader = RecordingReader(f)
            except ProtocolError as err:
                raise DeviceError(f"replay {path}: {err}") from err
            if self.recording_header is None:
                self.recording_header = reader.header
            for chunk in reader:
                delay_s = first_delay_s if previous_s is None else chunk.rx_time_s - previous_s
                previous_s = chunk.rx_time_s
                yield chunk, max(0.0, delay_s)
            if reader.torn_bytes or reader.skipped_bytes:
                log.warning(
                    "%s: torn tail of %d bytes, %d corrupt bytes skipped",
                    path,
                    reader.torn_bytes,
                    reader.skipped_bytes,
                )
            torn_bytes += reader.torn_bytes
            skipped_bytes += reader.skipped_bytes
        self.torn_bytes, self.skipped_bytes = torn_bytes, skipped_bytes

    def _open_file(self, path: str | None = None) -> BinaryIO:
        if self._file is not None:
            self._file.close()
        path = self._settings.path if path is None else path
        parts = self._settings.paths
        self._bytes_before = sum(self._sizes.get(p, 0) for p in parts[: parts.index(path)])
        try:
            self._file = open_session_file(path)
        except OSError as err:
            raise DeviceError(f"replay {path}: {err}") from err
        return self._file

    def _bytes_pass(self, first_delay_s: float) -> Iterator[tuple[Chunk, float]]:
        del first_delay_s  # byte-paced passes follow on without a gap
        f = self._open_file()
        rate = self._settings.rate_bytes_per_s
        header = self.log_header
        day = None if header is None else header.date_hint
        start_s = (
            0.0 if day is None else dt.datetime(*day.timetuple()[:3], tzinfo=dt.UTC).timestamp()
        )
        f.seek(0 if header is None else header.length_bytes)
        cookie = None if header is None else header.delay_cookie
        if cookie is not None:
            separator, piece_s = cookie
            for k, piece in enumerate(p for p in f.read().split(separator) if p):
                yield Chunk(piece, start_s + (k + 1) * piece_s), piece_s
            return
        sent = 0
        for piece in _line_pieces(f, self._settings.chunk_bytes):
            sent += len(piece)
            yield Chunk(piece, start_s + sent / rate), len(piece) / rate


def _check_parts(paths: tuple[str, ...]) -> None:
    """Several files replay as one session when each is one of our recordings."""
    for path in paths:
        try:
            head = read_head(path, 32)
        except OSError as err:
            raise DeviceError(f"replay {path}: {err}") from err
        if not looks_like_recording(head):
            raise DeviceError(
                f"replay {path}: not a markovgps recording; several files replay as one "
                "session only when they are (the parts of a rotated recording)"
            )


def _line_pieces(f: BinaryIO, chunk_bytes: int) -> Iterator[bytes]:
    """The stream cut after each LF, and at least every ``chunk_bytes`` bytes."""
    buf = b""
    while True:
        try:
            block = f.read(_BLOCK_BYTES)
        except (EOFError, OSError) as err:  # a torn gzip file: replay up to the tear
            log.warning("%s: %s; replayed up to there", getattr(f, "name", "replay"), err)
            block = b""
        buf += block
        pos = 0
        while True:
            end = buf.find(b"\n", pos, pos + chunk_bytes)
            if end >= 0:
                cut = end + 1
            elif len(buf) - pos >= chunk_bytes:
                cut = pos + chunk_bytes
            elif not block and pos < len(buf):
                cut = len(buf)
            else:
                break
            yield buf[pos:cut]
            pos = cut
        buf = buf[pos:]
        if not block:
            return
