"""Our recording format: raw receiver bytes with their receive times, torn-tail safe.

Format version 1 (all integers big-endian)::

    header   b"MARKOVGPS-RECORDING 1 " + JSON object + b"\\n"
             JSON members: "device" (the device URI or path recorded), "live" (bool),
             "created_s" (POSIX seconds), "part" (rotation index, 0 for the first file)
    record   sync    2 bytes  0xE7 0x4D
             length  u32      number of data bytes (at most MAX_CHUNK_BYTES)
             rx_time f64      receive time, POSIX seconds
             data    length bytes, exactly as read from the device
             crc     u32      CRC-32 (zlib) of length, rx_time and data

The writer flushes each record to the OS as it is written, so a crash or ``kill -9`` loses at
most the record being written; the reader stops at a torn tail (counted in ``torn_bytes``) and
re-synchronises on the sync word past a corrupted record (counted in ``skipped_bytes``), so
everything before the damage is recovered. Files of a rotated set (``stem.0000.ext``,
``stem.0001.ext``, ...) each carry their own header and replay on their own.
"""

from __future__ import annotations

import json
import logging
import os
import struct
import time
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from markovgps.core.errors import ProtocolError

from .sources.base import ByteSource, Chunk, WrappedByteSource

log = logging.getLogger(__name__)

FORMAT_VERSION = 1
MAGIC = b"MARKOVGPS-RECORDING "
SYNC = b"\xe7\x4d"
MAX_CHUNK_BYTES = 1 << 20
MAX_HEADER_BYTES = 4096
_FIELDS = struct.Struct(">Id")  # length, rx_time
_CRC = struct.Struct(">I")
_PREFIX_BYTES = len(SYNC) + _FIELDS.size
_READ_BLOCK_BYTES = 1 << 16


@dataclass(frozen=True, slots=True)
class RecordingHeader:
    """What the header line says: the version, the device recorded, whether it was live."""

    version: int
    device: str
    live: bool
    created_s: float
    part: int = 0


def looks_like_recording(head: bytes) -> bool:
    """True when ``head`` (the first bytes of a file) starts like one of our recordings."""
    return bool(head) and (head.startswith(MAGIC) or MAGIC.startswith(head))


def encode_header(header: RecordingHeader) -> bytes:
    body = {
        "device": header.device,
        "live": header.live,
        "created_s": header.created_s,
        "part": header.part,
    }
    line = MAGIC + f"{header.version} ".encode() + json.dumps(body).encode() + b"\n"
    if len(line) > MAX_HEADER_BYTES:
        raise ValueError(f"recording header of {len(line)} bytes is too long")
    return line


def encode_record(chunk: Chunk) -> bytes:
    """One record for ``chunk``; raises ValueError for data over MAX_CHUNK_BYTES."""
    if len(chunk.data) > MAX_CHUNK_BYTES:
        raise ValueError(f"chunk of {len(chunk.data)} bytes exceeds {MAX_CHUNK_BYTES}")
    fields = _FIELDS.pack(len(chunk.data), chunk.rx_time_s)
    crc = zlib.crc32(chunk.data, zlib.crc32(fields))
    return SYNC + fields + chunk.data + _CRC.pack(crc)


def _parse_header(line: bytes) -> RecordingHeader:
    rest = line[len(MAGIC) :].rstrip(b"\n")
    version_text, _, body = rest.partition(b" ")
    try:
        version = int(version_text)
        fields = json.loads(body)
        if version != FORMAT_VERSION:
            raise ProtocolError(f"recording format version {version} is not supported")
        return RecordingHeader(
            version=version,
            device=str(fields["device"]),
            live=bool(fields["live"]),
            created_s=float(fields["created_s"]),
            part=int(fields.get("part", 0)),
        )
    except (ValueError, KeyError, TypeError) as err:
        raise ProtocolError(f"bad recording header {line[:80]!r}: {err}") from None


class RecordingReader:
    """Iterate the chunks of a recording; tolerant of a torn tail and corrupted records.

    ``header`` is None when the file ends inside the header (then there are no chunks).
    After iteration, ``torn_bytes`` is the size of the unusable tail and ``skipped_bytes`` the
    bytes jumped over between valid records.
    """

    def __init__(self, stream: BinaryIO) -> None:
        self._stream = stream
        self._buf = bytearray()
        self._pos = 0
        self._eof = False
        self.torn_bytes = 0
        self.skipped_bytes = 0
        self.records = 0
        self.header = self._read_header()

    @classmethod
    def open(cls, path: str | os.PathLike[str]) -> RecordingReader:
        return cls(open(path, "rb"))

    def close(self) -> None:
        self._stream.close()

    def _fill(self, needed: int) -> bool:
        """Make ``needed`` bytes available from the current position; False at end of file."""
        while len(self._buf) - self._pos < needed and not self._eof:
            if self._pos > _READ_BLOCK_BYTES:
                del self._buf[: self._pos]
                self._pos = 0
            block = self._stream.read(max(_READ_BLOCK_BYTES, needed))
            if not block:
                self._eof = True
            self._buf += block
        return len(self._buf) - self._pos >= needed

    def _read_header(self) -> RecordingHeader | None:
        self._fill(MAX_HEADER_BYTES)
        head = bytes(self._buf[:MAX_HEADER_BYTES])
        if not looks_like_recording(head) and head:
            raise ProtocolError("not a markovgps recording (no MARKOVGPS-RECORDING header)")
        end = head.find(b"\n")
        if end < 0:
            if len(head) >= MAX_HEADER_BYTES:
                raise ProtocolError("recording header line is too long")
            self.torn_bytes = len(head)  # torn inside the header
            self._pos = len(self._buf)
            return None
        self._pos = end + 1
        return _parse_header(head[: end + 1])

    def __iter__(self) -> Iterator[Chunk]:
        if self.header is None:
            return
        bad_run = 0  # bytes passed over since the last valid record
        while self._fill(1):
            chunk, size = self._record_here()
            if chunk is not None:
                self.skipped_bytes += bad_run
                bad_run = 0
                self._pos += size
                self.records += 1
                yield chunk
                continue
            # No valid record here: move to the next sync word (or to the buffer's last byte,
            # which may be the first half of one) and try again.
            found = self._buf.find(SYNC, self._pos + 1)
            target = found if found >= 0 else max(self._pos + 1, len(self._buf) - 1)
            bad_run += target - self._pos
            self._pos = target
        self.torn_bytes = bad_run + len(self._buf) - self._pos
        self._pos = len(self._buf)

    def _record_here(self) -> tuple[Chunk | None, int]:
        """The record at the current position and its size; (None, 0) if none or torn."""
        if not self._fill(_PREFIX_BYTES) or self._buf[self._pos : self._pos + 2] != SYNC:
            return None, 0
        length, rx_time_s = _FIELDS.unpack_from(self._buf, self._pos + 2)
        size = _PREFIX_BYTES + length + _CRC.size
        if length > MAX_CHUNK_BYTES or not self._fill(size):
            return None, 0
        pos = self._pos
        fields = bytes(self._buf[pos + 2 : pos + _PREFIX_BYTES])
        data = bytes(self._buf[pos + _PREFIX_BYTES : pos + _PREFIX_BYTES + length])
        (crc,) = _CRC.unpack_from(self._buf, pos + _PREFIX_BYTES + length)
        if zlib.crc32(data, zlib.crc32(fields)) != crc:
            return None, 0
        return Chunk(data, rx_time_s), size


def read_recording(path: str | os.PathLike[str]) -> tuple[RecordingHeader | None, list[Chunk]]:
    """All chunks of a (small) recording file, for tests and tools."""
    reader = RecordingReader.open(path)
    try:
        return reader.header, list(reader)
    finally:
        reader.close()


class RecordingWriter:
    """Write one recording file; refuses to overwrite an existing file."""

    def __init__(
        self, path: str | os.PathLike[str], device: str, live: bool, part: int = 0
    ) -> None:
        self.path = Path(path)
        self._file = open(self.path, "xb")  # noqa: SIM115 -- closed by close()
        header = RecordingHeader(FORMAT_VERSION, device, live, time.time(), part)
        self._file.write(encode_header(header))
        self._file.flush()
        self.bytes_written = self._file.tell()
        self.first_rx_time_s: float | None = None
        self.records = 0

    def write(self, chunk: Chunk) -> None:
        record = encode_record(chunk)
        self._file.write(record)
        self._file.flush()  # to the OS at once: a killed process loses at most this record
        self.bytes_written += len(record)
        self.records += 1
        if self.first_rx_time_s is None:
            self.first_rx_time_s = chunk.rx_time_s

    def close(self) -> None:
        if self._file.closed:
            return
        self._file.flush()
        os.fsync(self._file.fileno())
        self._file.close()


class Recorder:
    """Record chunks to ``out``, rotating to a new file by size and/or by recorded time.

    Without rotation (both limits None) it writes exactly ``out``. With rotation it writes
    ``stem.0000.ext``, ``stem.0001.ext``, ...; a file is closed and the next started when the
    next record would take it past ``max_bytes``, or when a chunk arrives ``max_age_s`` or more
    after the file's first chunk (receive times, so replays rotate deterministically).
    """

    def __init__(
        self,
        out: str | os.PathLike[str],
        device: str,
        live: bool = True,
        max_bytes: int | None = None,
        max_age_s: float | None = None,
    ) -> None:
        self._out = Path(out)
        self._device = device
        self._live = live
        self._max_bytes = max_bytes
        self._max_age_s = max_age_s
        self._part = 0
        self.files: list[Path] = []
        self.chunks = 0
        self.data_bytes = 0
        self._writer = self._new_writer()

    @property
    def rotating(self) -> bool:
        return self._max_bytes is not None or self._max_age_s is not None

    def _new_writer(self) -> RecordingWriter:
        path = self._out
        if self.rotating:
            path = self._out.with_name(f"{self._out.stem}.{self._part:04d}{self._out.suffix}")
        writer = RecordingWriter(path, self._device, self._live, self._part)
        self.files.append(path)
        log.info("recording to %s", path)
        return writer

    def write(self, chunk: Chunk) -> None:
        w = self._writer
        if w.records and (
            (
                self._max_bytes is not None
                and w.bytes_written + _PREFIX_BYTES + len(chunk.data) + _CRC.size > self._max_bytes
            )
            or (
                self._max_age_s is not None
                and w.first_rx_time_s is not None
                and chunk.rx_time_s - w.first_rx_time_s >= self._max_age_s
            )
        ):
            w.close()
            self._part += 1
            self._writer = w = self._new_writer()
        w.write(chunk)
        self.chunks += 1
        self.data_bytes += len(chunk.data)

    def close(self) -> None:
        self._writer.close()


class RecordingTee(WrappedByteSource):
    """A byte source that records every chunk it delivers (the daemon's optional recorder).

    Wraps ``inner`` (typically a reconnecting live source); each chunk ``read`` returns is
    first written to ``recorder``. ``close`` closes both.
    """

    def __init__(self, inner: ByteSource, recorder: Recorder) -> None:
        super().__init__(inner)
        self._recorder = recorder

    def open(self) -> None:
        self._inner.open()

    def close(self) -> None:
        self._inner.close()
        self._recorder.close()

    def fileno(self) -> int | None:
        return self._inner.fileno()

    def write(self, data: bytes) -> None:
        self._inner.write(data)

    def read(self, timeout_s: float) -> Chunk | None:
        chunk = self._inner.read(timeout_s)
        if chunk is not None:
            self._recorder.write(chunk)
        return chunk
