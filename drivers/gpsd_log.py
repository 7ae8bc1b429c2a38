"""Recorded receiver sessions in gpsd's ``.log`` format (header comments + raw bytes).

A gpsd regression log starts with ``#`` lines (``# Name:``, ``# Date: yyyy-mm-dd``,
``# Transport: TCP``, ``# Delay-Cookie: | 0.01``, ...) followed by the receiver's bytes
exactly as sent. :func:`parse_gpsd_log` splits the two and reads the keys that change how
the body is decoded:

* ``# Date:`` -> :attr:`GpsdLog.date_hint` (century of two-digit years, GPS week
  rollover), as gpsd uses it; ``# Date = ...`` is not recognised, as in gpsd.
* ``# Delay-Cookie: <char> <seconds>`` -> the cookie character is removed from the body
  (gpsfake cuts the feed at it and never sends it).
* ``# Transport:`` is reported, not used (all transports deliver the same bytes).

A file without a header (a plain capture) is all body.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from datetime import date

from .session_files import read_session_bytes

DATE_COMMENT_PREFIX = b" Date: "


def parse_date_comment(payload: bytes) -> date | None:
    """The date of a ``# Date: yyyy-mm-dd`` comment payload (text after ``#``), else None."""
    if not payload.startswith(DATE_COMMENT_PREFIX):
        return None
    text = payload[len(DATE_COMMENT_PREFIX) :].strip()[:10].decode("ascii", "replace")
    try:
        return date.fromisoformat(text)
    except ValueError:
        return None


@dataclass(frozen=True, slots=True)
class GpsdLog:
    """The parts of a gpsd-style log."""

    header: tuple[str, ...]  # header lines, without the leading '#' and the line end
    date_hint: date | None
    transport: str | None
    delay_cookie: bytes | None
    body: bytes


def parse_gpsd_log(data: bytes) -> GpsdLog:
    """Split a log's bytes into its ``#`` header and its body."""
    header: list[str] = []
    date_hint: date | None = None
    transport: str | None = None
    cookie: bytes | None = None
    pos = 0
    while data.startswith(b"#", pos):
        end = data.find(b"\n", pos)
        end = len(data) if end < 0 else end + 1
        text = data[pos + 1 : end].rstrip(b"\r\n")
        header.append(text.decode("utf-8", "replace"))
        hint = parse_date_comment(text)
        if hint is not None:
            date_hint = hint
        words = text.split()
        if len(words) >= 2 and words[0] == b"Transport:":
            transport = words[1].decode("ascii", "replace")
        if len(words) >= 2 and words[0] == b"Delay-Cookie:" and len(words[1]) == 1:
            cookie = words[1]
        pos = end
    body = data[pos:]
    if cookie is not None:
        body = body.replace(cookie, b"")
    return GpsdLog(tuple(header), date_hint, transport, cookie, body)


def read_gpsd_log(path: str | os.PathLike[str]) -> GpsdLog:
    """Read and split the log at ``path``."""
    return parse_gpsd_log(read_session_bytes(path))
