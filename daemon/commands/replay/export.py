"""Writers of replayed sessions: CSV, GPX 1.1 and JSON Lines, one row per epoch.

The format is named by the output file's suffix (:func:`format_of`). Columns (CSV header,
JSON keys), degrees / metres / POSIX seconds, empty (CSV) or null (JSON) where absent:

``time_iso, time_s, mode, filtered, gated, raw_lat_deg, raw_lon_deg, raw_alt_m, lat_deg,
lon_deg, alt_m, sigma_e_m, sigma_n_m, sigma_u_m``, then with smoothing ``smooth_lat_deg,
smooth_lon_deg, smooth_alt_m, smooth_sigma_e_m, smooth_sigma_n_m, smooth_sigma_u_m``, then
for a simulated session ``true_lat_deg, true_lon_deg, true_alt_m``.

GPX: one track of the published fixes (the smoothed ones with smoothing, where present), a
``trkpt`` per epoch with a position, with ``ele`` and ``time`` when known.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Iterable
from pathlib import Path
from typing import TextIO
from xml.sax.saxutils import quoteattr

from markovgps.core.errors import MarkovGpsError
from markovgps.daemon.commands.replay.session import ReplayRow
from markovgps.daemon.service.gpsd_json import iso8601_ms

FORMATS = {".csv": "csv", ".gpx": "gpx", ".jsonl": "jsonl"}

BASE_COLUMNS = (
    "time_iso",
    "time_s",
    "mode",
    "filtered",
    "gated",
    "raw_lat_deg",
    "raw_lon_deg",
    "raw_alt_m",
    "lat_deg",
    "lon_deg",
    "alt_m",
    "sigma_e_m",
    "sigma_n_m",
    "sigma_u_m",
)
SMOOTH_COLUMNS = (
    "smooth_lat_deg",
    "smooth_lon_deg",
    "smooth_alt_m",
    "smooth_sigma_e_m",
    "smooth_sigma_n_m",
    "smooth_sigma_u_m",
)
TRUTH_COLUMNS = ("true_lat_deg", "true_lon_deg", "true_alt_m")


class ExportError(MarkovGpsError):
    """An output file the replay cannot write (unknown format)."""


def format_of(path: Path) -> str:
    """'csv', 'gpx' or 'jsonl' for ``path``'s suffix; ExportError for any other."""
    fmt = FORMATS.get(path.suffix.lower())
    if fmt is None:
        raise ExportError(f"{path}: unknown output format (use .csv, .gpx or .jsonl)")
    return fmt


def columns(*, smooth: bool, truth: bool) -> tuple[str, ...]:
    """The columns of a session with or without smoothing and truth."""
    return BASE_COLUMNS + (SMOOTH_COLUMNS if smooth else ()) + (TRUTH_COLUMNS if truth else ())


def row_values(row: ReplayRow, names: Iterable[str]) -> dict[str, object]:
    """``row`` as {column: value} (None where absent)."""
    values: dict[str, object] = {}
    for name in names:
        if name == "time_iso":
            values[name] = None if row.time_s is None else iso8601_ms(row.time_s)
        else:
            value = getattr(row, name)
            values[name] = None if isinstance(value, float) and not math.isfinite(value) else value
    return values


def _csv_cell(value: object) -> object:
    if value is None:
        return ""
    if isinstance(value, bool):
        return int(value)
    if isinstance(value, float):
        return repr(value)
    return value


def write_csv(rows: Iterable[ReplayRow], out: TextIO, names: tuple[str, ...]) -> int:
    """Write a header and one line per row; returns the rows written."""
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(names)
    n = 0
    for row in rows:
        writer.writerow([_csv_cell(v) for v in row_values(row, names).values()])
        n += 1
    return n


def write_jsonl(rows: Iterable[ReplayRow], out: TextIO, names: tuple[str, ...]) -> int:
    """Write one JSON object per row; returns the rows written."""
    n = 0
    for row in rows:
        out.write(json.dumps(row_values(row, names), allow_nan=False) + "\n")
        n += 1
    return n


def write_gpx(rows: Iterable[ReplayRow], out: TextIO, *, name: str, smooth: bool) -> int:
    """Write a GPX 1.1 document with one track; returns the track points written."""
    out.write(
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<gpx version="1.1" creator="markovgps replay" xmlns="http://www.topografix.com/GPX/1/1">\n'
        f"<trk><name>{_text(name)}</name><trkseg>\n"
    )
    n = 0
    for row in rows:
        lat, lon, alt = row.lat_deg, row.lon_deg, row.alt_m
        if smooth and row.smooth_lat_deg is not None:
            lat, lon, alt = row.smooth_lat_deg, row.smooth_lon_deg, row.smooth_alt_m
        if lat is None or lon is None:
            continue
        parts = [f'<trkpt lat="{lat:.9f}" lon="{lon:.9f}">']
        if alt is not None:
            parts.append(f"<ele>{alt:.3f}</ele>")
        if row.time_s is not None:
            parts.append(f"<time>{iso8601_ms(row.time_s)}</time>")
        parts.append("</trkpt>\n")
        out.write("".join(parts))
        n += 1
    out.write("</trkseg></trk>\n</gpx>\n")
    return n


def _text(value: str) -> str:
    return quoteattr(value)[1:-1]


def write_rows(
    rows: Iterable[ReplayRow], path: Path, *, smooth: bool, truth: bool, name: str
) -> int:
    """Write ``rows`` to ``path`` in the format its suffix names; returns the items written.

    Raises ExportError for an unknown suffix (before creating the file) and OSError.
    """
    fmt = format_of(path)
    names = columns(smooth=smooth, truth=truth)
    with path.open("w", encoding="utf-8", newline="") as out:
        if fmt == "csv":
            return write_csv(rows, out, names)
        if fmt == "jsonl":
            return write_jsonl(rows, out, names)
        return write_gpx(rows, out, name=name, smooth=smooth)
