"""Opening recorded session files: plain or gzip-compressed, told apart by their first bytes.

Every reader of a session file (replay, decode, calibrate, the recording reader) opens it
here, so a ``.nmea.gz`` is read as it is, in place, without a temporary copy. A gzip file is
recognised by its magic bytes (1f 8b), whatever its name; anything else is read as stored.
A truncated gzip file reads up to its tear (logged), as a torn recording does.
"""

from __future__ import annotations

import gzip
import logging
import os
from typing import BinaryIO, cast

log = logging.getLogger(__name__)

GZIP_MAGIC = b"\x1f\x8b"
_BLOCK_BYTES = 1 << 16


class _GzipToTheTear(gzip.GzipFile):
    """A gzip file whose reads end at a truncated file's tear (logged once) instead of
    losing the block read last to an EOFError."""

    torn = False

    def read1(self, size: int = -1) -> bytes:
        """As :meth:`read`: a text wrapper reads through this one."""
        if self.torn:
            return b""
        try:
            return super().read1(size)
        except (EOFError, gzip.BadGzipFile) as err:
            self.torn = True
            log.warning("%s: compressed file ends early (%s)", self.name, err)
            return b""

    def read(self, size: int | None = -1) -> bytes:
        want = -1 if size is None or size < 0 else size
        out = bytearray()
        while not self.torn and (want < 0 or len(out) < want):
            piece = self.read1(_BLOCK_BYTES if want < 0 else want - len(out))
            if not piece:
                break
            out += piece
        return bytes(out)


def is_gzip(path: str | os.PathLike[str]) -> bool:
    """True when the file at ``path`` starts with gzip's magic bytes (OSError if unreadable)."""
    with open(path, "rb") as f:
        return f.read(2) == GZIP_MAGIC


def open_session_file(path: str | os.PathLike[str]) -> BinaryIO:
    """``path`` opened for reading bytes, decompressed as it is read when it is gzip.

    Raises OSError when the file cannot be opened, ``gzip.BadGzipFile`` (an OSError) when a
    gzip file is corrupt.
    """
    if is_gzip(path):
        return cast(BinaryIO, _GzipToTheTear(path, "rb"))
    return open(path, "rb")


def read_session_bytes(path: str | os.PathLike[str]) -> bytes:
    """The whole (decompressed) content of ``path``; OSError as above."""
    with open_session_file(path) as f:
        return f.read()


def read_head(path: str | os.PathLike[str], size: int) -> bytes:
    """Up to ``size`` first (decompressed) bytes of ``path``; OSError as above."""
    with open_session_file(path) as f:
        return f.read(size)
