"""Recorded receiver sessions in gpsd's ``.log`` format (header comments + raw bytes).

A gpsd regression log starts with ``#`` lines (``# Name:``, ``# Date: yyyy-mm-dd``,
``# Transport: TCP``, ``# Delay-Cookie: | 0.01``, ...) followed by the receiver's bytes
exactly as sent. :func:`parse_gpsd_log` splits the two and reads the keys that change how
the body is decoded:

* ``# Date:`` -> :attr:`GpsdLog.date_hint` (century of two-digit years, GPS week
  rollover), as gpsd uses it; ``# Date = ...`` is not recognised, as in gpsd.
* ``# Delay-Cookie: <char> <seconds>`` -> the cookie character is removed from the body
  (gpsfake cuts the feed at it, waits the seconds and never sends it).
* ``# Transport:`` is reported, not used (all transports deliver the same bytes).

A file without a header (a plain capture) is all body. :func:`parse_log_header` is the one
reader of these headers: the replay source uses it too.
"""

from __future__ import annotations

import logging
import os
import re
from dataclasses import dataclass
from datetime import date
from pathlib import Path

log = logging.getLogger(__name__)

DATE_COMMENT_PREFIX = b" Date: "
_HEADER_KEY = re.compile(rb"^\s*([A-Za-z][A-Za-z0-9_-]*):\s?(.*?)\s*$")
_DATE = re.compile(r"\s*(\d{4})-(\d{1,2})-(\d{1,2})(?!\d)")


def parse_date_text(text: str) -> date | None:
    """The date of ``yyyy-mm-dd`` text (month and day of one or two digits, as gpsd's logs
    write them: ``2020-2-1``), else None."""
    match = _DATE.match(text)
    if match is None:
        return None
    try:
        return date(int(match.group(1)), int(match.group(2)), int(match.group(3)))
    except ValueError:
        return None


def parse_date_comment(payload: bytes) -> date | None:
    """The date of a ``# Date: yyyy-mm-dd`` comment payload (text after ``#``), else None."""
    if not payload.startswith(DATE_COMMENT_PREFIX):
        return None
    return parse_date_text(payload[len(DATE_COMMENT_PREFIX) :].decode("ascii", "replace"))


@dataclass(frozen=True, slots=True)
class LogHeader:
    """A gpsd log's leading ``#`` lines.

    ``lines`` without the ``#`` and the line end; ``fields`` the ``Key: value`` pairs (the
    first of a repeated key); ``delay_cookie`` the cookie character and the delay in seconds
    gpsfake waits at each (both present, or None); ``length_bytes`` the bytes the header
    takes before the body.
    """

    lines: tuple[str, ...]
    fields: dict[str, str]
    date_hint: date | None
    transport: str | None
    delay_cookie: tuple[bytes, float] | None
    length_bytes: int


def parse_log_header(data: bytes) -> LogHeader:
    """The header of a log whose first bytes are ``data`` (complete lines only)."""
    lines: list[str] = []
    fields: dict[str, str] = {}
    pos = 0
    while data.startswith(b"#", pos):
        end = data.find(b"\n", pos)
        if end < 0:
            break
        text = data[pos + 1 : end].rstrip(b"\r")
        lines.append(text.decode("utf-8", "replace"))
        match = _HEADER_KEY.match(text)
        if match:
            fields.setdefault(
                match.group(1).decode("ascii"), match.group(2).decode("utf-8", "replace")
            )
        pos = end + 1
    date_text = fields.get("Date")
    date_hint = None if date_text is None else parse_date_text(date_text)
    if date_text is not None and date_hint is None:
        log.warning("ignoring unparsable # Date: %r", date_text)
    return LogHeader(
        tuple(lines),
        fields,
        date_hint,
        (fields.get("Transport") or "").split()[0] if fields.get("Transport") else None,
        _delay_cookie(fields.get("Delay-Cookie")),
        pos,
    )


def _delay_cookie(value: str | None) -> tuple[bytes, float] | None:
    if not value:
        return None
    parts = value.split()
    try:
        if len(parts) == 2 and len(parts[0]) == 1:
            return parts[0].encode("latin-1"), float(parts[1])
    except ValueError:
        pass
    log.warning("ignoring malformed Delay-Cookie header %r", value)
    return None


@dataclass(frozen=True, slots=True)
class GpsdLog:
    """The parts of a gpsd-style log: its header and its body (the cookie removed)."""

    header: LogHeader
    body: bytes

    @property
    def date_hint(self) -> date | None:
        """The ``# Date:`` header's date."""
        return self.header.date_hint


def parse_gpsd_log(data: bytes) -> GpsdLog:
    """Split a log's bytes into its ``#`` header and its body."""
    header = parse_log_header(data)
    body = data[header.length_bytes :]
    if header.delay_cookie is not None:
        body = body.replace(header.delay_cookie[0], b"")
    return GpsdLog(header, body)


def read_gpsd_log(path: str | os.PathLike[str]) -> GpsdLog:
    """Read and split the log at ``path``."""
    return parse_gpsd_log(Path(path).read_bytes())
