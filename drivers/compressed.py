"""Files that may be gzip-compressed (recorded sessions usually are): read as their content.

A file is gzip when it starts with the gzip magic bytes (1f 8b), whatever its name.
"""

from __future__ import annotations

import gzip
import os
from pathlib import Path
from typing import BinaryIO, cast

GZIP_MAGIC = b"\x1f\x8b"


def open_maybe_gzip(path: str | os.PathLike[str]) -> BinaryIO:
    """``path`` opened for binary reading; a gzip file as its decompressed content."""
    f = Path(path).open("rb")  # noqa: SIM115 -- returned open, the caller closes it
    if f.read(2) == GZIP_MAGIC:
        f.close()
        return cast(BinaryIO, gzip.open(path, "rb"))
    f.seek(0)
    return f


def read_maybe_gzip(path: str | os.PathLike[str]) -> bytes:
    """The whole content of ``path``, decompressed when it is gzip; OSError when it cannot
    be read (a truncated gzip file included)."""
    with open_maybe_gzip(path) as f:
        try:
            return f.read()
        except EOFError as err:
            raise OSError(f"{path}: truncated gzip file") from err
