"""What RINEX observation and navigation files share: opening, header lines, numbers, time.

* :func:`open_text` opens a file as text lines, gzip detected by its magic bytes (not the
  name); a Hatanaka-compressed (CRINEX) or Unix-compressed (``.Z``) file and a file that is
  not RINEX are refused with a :class:`~markovgps.core.errors.ProtocolError` that says what
  the file is; an unreadable file is a :class:`~markovgps.core.errors.DeviceError`.
* :func:`fortran_float` reads an F/E/D field (``' .450000000000D+02'``).
* :func:`gps_week_tow` turns a RINEX epoch (calendar date and time, GPS time) into the GPS
  week and seconds of week.

A RINEX header line holds its content in columns 1-60 and its label in columns 61-80.
"""

from __future__ import annotations

import datetime as dt
import gzip
import io
import logging
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO, TextIO

from markovgps.core.errors import DeviceError, ProtocolError

log = logging.getLogger(__name__)

GZIP_MAGIC = b"\x1f\x8b"
COMPRESS_MAGIC = b"\x1f\x9d"  # Unix compress (.Z)
LABEL_COLUMN = 60
FIRST_LINE_LIMIT = 256  # characters: a binary file without line ends is not read whole
VERSION_LABEL = "RINEX VERSION / TYPE"
HATANAKA_LABEL = "CRINEX VERS   / TYPE"
_GPS_EPOCH_ORDINAL = dt.date(1980, 1, 6).toordinal()
_SECONDS_PER_DAY = 86_400


@dataclass(frozen=True, slots=True)
class VersionLine:
    """The first header line: format version, file type (``O``, ``N``, ``G``, ...) and the
    satellite system letter of columns 41 (``G``, ``R``, ``E``, ``M`` mixed; blank = GPS)."""

    version: float
    file_type: str
    system: str


def _open_stream(name: str) -> TextIO:
    """``name`` as a text stream, gunzipped when it starts with gzip's magic bytes."""
    try:
        raw = open(name, "rb")  # noqa: SIM115 -- handed to the caller, who closes it
    except OSError as err:
        raise DeviceError(f"{name}: {err.strerror or err}") from err
    magic = raw.peek(2)[:2]
    if magic == COMPRESS_MAGIC:
        raw.close()
        raise ProtocolError(f"{name}: Unix-compressed (.Z); uncompress it first")
    stream = _TruncatedGzipEnds(name, raw) if magic == GZIP_MAGIC else raw
    return io.TextIOWrapper(stream, encoding="latin-1", newline=None)


class _TruncatedGzipEnds(gzip.GzipFile):
    """gzip data whose truncated or corrupt end is an end of file (with one warning): what
    was decompressed before it is delivered, nothing after it is invented."""

    def __init__(self, name: str, raw: BinaryIO) -> None:
        super().__init__(fileobj=raw)
        self._display_name = name
        self._raw = raw
        self.ended_early = False

    def read(self, size: int | None = -1) -> bytes:
        try:
            return super().read(size)
        except (EOFError, gzip.BadGzipFile) as err:
            return self._end(err)

    def read1(self, size: int = -1) -> bytes:
        try:
            return super().read1(size)
        except (EOFError, gzip.BadGzipFile) as err:
            return self._end(err)

    def _end(self, err: Exception) -> bytes:
        if not self.ended_early:
            self.ended_early = True
            log.warning("%s: compressed data ends early (%s)", self._display_name, err)
        return b""

    def close(self) -> None:
        super().close()
        self._raw.close()


def _first_line(text: TextIO, name: str) -> str:
    try:
        return text.readline(FIRST_LINE_LIMIT)
    except OSError as err:  # not gzip after all (a bad header)
        raise ProtocolError(f"{name}: unreadable gzip data ({err})") from err


def open_text(path: str | Path) -> tuple[TextIO, VersionLine]:
    """``path`` opened as text (gzip or plain) and its checked first line.

    The returned stream is positioned after the first line; the caller closes it.
    """
    name = str(path)
    text = _open_stream(name)
    try:
        first = _first_line(text, name)
        label = first[LABEL_COLUMN:].strip()
        if label.startswith("CRINEX"):
            raise ProtocolError(
                f"{name}: a Hatanaka-compressed RINEX file (CRINEX, .crx/.d): not supported; "
                "expand it first with RNXCMP's crx2rnx"
            )
        if label != VERSION_LABEL:
            raise ProtocolError(
                f"{name}: not a RINEX file (its first line has no {VERSION_LABEL!r} label)"
            )
        try:
            version = float(first[:9])
        except ValueError:
            raise ProtocolError(f"{name}: RINEX version {first[:9].strip()!r} unreadable") from None
        return text, VersionLine(version, first[20:21].upper(), first[40:41].upper() or " ")
    except BaseException:
        text.close()
        raise


def header_lines(text: TextIO) -> Iterator[tuple[str, str]]:
    """(content of columns 1-60, label) of each header line up to END OF HEADER (excluded)."""
    for raw in text:
        line = raw.rstrip("\r\n")
        label = line[LABEL_COLUMN:].strip()
        if label == "END OF HEADER":
            return
        yield line[:LABEL_COLUMN], label


def fortran_float(text: str) -> float:
    """A Fortran F/E/D field as a float; raises ValueError when it is not a number."""
    return float(text.replace("D", "E").replace("d", "e"))


def gps_week_tow(
    year: int, month: int, day: int, hour: int, minute: int, second: float
) -> tuple[int, float]:
    """GPS week and seconds of week of a calendar time in the GPS time scale.

    Raises ValueError for an impossible date.
    """
    days = dt.date(year, month, day).toordinal() - _GPS_EPOCH_ORDINAL
    week, day_of_week = divmod(days, 7)
    return week, day_of_week * _SECONDS_PER_DAY + hour * 3600 + minute * 60 + second


def full_year(two_digits: int) -> int:
    """RINEX 2's two-digit year: 80-99 are 1980-1999, 00-79 are 2000-2079."""
    return two_digits + (1900 if two_digits >= 80 else 2000)


def is_rinex_observation(path: str | Path) -> bool:
    """True when ``path`` starts like a RINEX observation file (plain or gzip), or like a
    Hatanaka-compressed one (so that opening it gives the error that names it).

    Cheap (the first line only) and light (no reader is imported): the replay source uses it
    to tell a RINEX session from a byte capture.
    """
    try:
        text = _open_stream(str(path))
    except (DeviceError, ProtocolError):
        return False
    with text:
        try:
            first = _first_line(text, str(path))
        except (ProtocolError, UnicodeDecodeError):
            return False
    label = first[LABEL_COLUMN:].strip()
    return label.startswith("CRINEX") or (label == VERSION_LABEL and first[20:21] in "Oo")
