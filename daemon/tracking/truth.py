"""Reference positions ("truth") to score a session's fixes against.

:func:`load_truth` reads what ``markovgps evaluate --truth`` names:

* an **RTKLIB solution file** (``.pos``) or any **session file** whose epochs carry their
  own dates: read as a session (:mod:`.session`) through :class:`~.stream.FixStream` without
  a filter, times in UTC as the decoder gives them (GPST converted there);
* an **NMEA file of GGA sentences** (a reference receiver's log, e.g. NovAtel SPAN's): GGA has
  no date, so each time of day is dated from the session's start (the day that puts the
  first sentence nearest to it, then a day more at each midnight rollover); heights are MSL
  plus the geoid separation. Sentences with a bad checksum are skipped and counted
  (:attr:`Truth.skipped`). A file whose epochs come dated (with RMC or ZDA) is read as a
  session instead;
* a **CSV file** with a header naming ``time_iso`` (ISO 8601, UTC unless it says otherwise)
  or ``time_s`` (POSIX seconds, UTC), ``lat_deg``, ``lon_deg``, ``alt_hae_m``; unreadable
  rows are skipped and counted;
* ``fix:LAT,LON,HAE``: one surveyed point (degrees, metres above the ellipsoid);
* ``ecef:X,Y,Z``: the same in ECEF metres (as a RINEX header's APPROX POSITION);
* ``mean``: the mean of the session's own raw fixes (the caller gives them);
* ``mean:FILE``: the mean of the raw fixes of another session file (or of the whole file
  when only a window of it is evaluated).

Means are taken in ECEF and turned back into geodetic coordinates. Files may be gzip.
Truth and fixes are matched by UTC time to the tenth of a second (:meth:`Truth.at`);
heights are ellipsoidal throughout.
"""

from __future__ import annotations

import csv
import datetime as dt
import io
import logging
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from markovgps.core.errors import MarkovGpsError
from markovgps.core.frames import ecef_to_geodetic, geodetic_to_ecef
from markovgps.drivers.decoder import DecoderCounters
from markovgps.drivers.epoch import Epoch, FixMode
from markovgps.drivers.framing import Framer
from markovgps.drivers.nmea import NmeaPosition, parse_sentence
from markovgps.drivers.session_files import read_session_bytes

from .fix import SmoothedFix

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
MATCH_TOLERANCE_S = 0.05  # half a tenth of a second: fixes and truth meet on the same tenth
DAY_S = 86_400.0
CSV_POSITION_COLUMNS = ("lat_deg", "lon_deg", "alt_hae_m")


class TruthError(MarkovGpsError):
    """A truth that cannot be read: names the source and what is wrong."""


@dataclass(frozen=True, slots=True, eq=False)
class Truth:
    """Reference positions: ``time_s`` (T,) sorted POSIX UTC seconds, or None for one point
    valid at all times; ``lat_deg``, ``lon_deg``, ``alt_hae_m`` (T,) or (1,) degrees and
    metres above the ellipsoid. ``skipped`` counts the records that could not be read."""

    description: str
    time_s: FloatArray | None
    lat_deg: FloatArray
    lon_deg: FloatArray
    alt_hae_m: FloatArray
    skipped: int = 0

    @property
    def epochs(self) -> int:
        return int(self.lat_deg.shape[0])

    def at(self, time_s: ArrayLike, tolerance_s: float = MATCH_TOLERANCE_S) -> FloatArray:
        """(N, 3) lat/lon/height of the truth at each of ``time_s`` (N,): the nearest truth
        epoch within ``tolerance_s``, NaN where there is none."""
        t = np.asarray(time_s, dtype=np.float64)
        out = np.full((t.shape[0], 3), math.nan)
        points = np.column_stack((self.lat_deg, self.lon_deg, self.alt_hae_m))
        if self.time_s is None:
            out[np.isfinite(t)] = points[0]
            return out
        if self.time_s.size == 0:
            return out
        ts = self.time_s
        if ts.size == 1:
            k = np.zeros(t.shape[0], dtype=np.intp)
        else:
            k = np.clip(np.searchsorted(ts, t), 1, ts.size - 1)
            left = k - 1
            k = np.where(np.abs(t - ts[left]) <= np.abs(ts[k] - t), left, k)
        ok = np.abs(self.time_s[k] - t) <= tolerance_s + 1e-9
        out[ok] = points[k[ok]]
        return out


def fixed_point(lat_deg: float, lon_deg: float, alt_hae_m: float, description: str) -> Truth:
    """A truth of one surveyed point."""
    return Truth(description, None, np.array([lat_deg]), np.array([lon_deg]), np.array([alt_hae_m]))


def mean_point(positions: ArrayLike, description: str) -> Truth:
    """The truth at the mean (in ECEF) of ``positions`` (N, 3): lat_deg, lon_deg, hae_m."""
    p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    p = p[np.all(np.isfinite(p), axis=1)]
    if p.shape[0] == 0:
        raise TruthError(f"{description}: no fix with a position and an ellipsoidal height")
    x, y, z = geodetic_to_ecef(p[:, 0], p[:, 1], p[:, 2])
    lat, lon, alt = ecef_to_geodetic(float(np.mean(x)), float(np.mean(y)), float(np.mean(z)))
    return fixed_point(float(lat), float(lon), float(alt), f"{description} ({p.shape[0]} fixes)")


def epoch_positions(epochs: list[Epoch]) -> tuple[FloatArray, FloatArray]:
    """Times (N,) and lat/lon/ellipsoidal height (N, 3) of the epochs with a dated 3-D fix."""
    rows = [
        (e.time_s, e.lat_deg, e.lon_deg, e.heights_m()[0])
        for e in epochs
        if e.has_position and e.mode >= FixMode.FIX_3D and e.time_s is not None
    ]
    rows = [r for r in rows if r[3] is not None]
    a = np.array(rows, dtype=np.float64).reshape(-1, 4)
    return a[:, 0], a[:, 1:]


def decode_session_file(path: str | os.PathLike[str]) -> tuple[list[Epoch], DecoderCounters]:
    """All epochs of a session file (through the tracking layer, no filter) and the
    decoder's counters; TruthError when the file cannot be read."""
    from .session import open_session
    from .stream import FixStream

    stream = FixStream(open_session(str(path)))
    try:
        stream.open()
        epochs = [out.raw for out in stream.run() if isinstance(out, SmoothedFix)]
    except MarkovGpsError as err:
        raise TruthError(f"{path}: {err}") from err
    return epochs, stream.decoder_counters


def load_truth(
    spec: str,
    *,
    session_start_s: float | None = None,
    own_positions: ArrayLike | None = None,
) -> Truth:
    """The truth ``spec`` names (see the module docstring).

    ``session_start_s`` (POSIX UTC) dates GGA-only files; ``own_positions`` (N, 3) are the
    session's raw fixes for ``mean``. Raises :class:`TruthError` with the reason.
    """
    if spec == "mean":
        if own_positions is None:
            raise TruthError("truth 'mean': the session's own fixes are not available")
        return mean_point(own_positions, "mean of the session's raw fixes")
    kind, _, rest = spec.partition(":")
    if kind in {"fix", "ecef"} and rest:
        values = _numbers(spec, rest)
        if kind == "fix":
            lat, lon, alt = values
            if not -90.0 <= lat <= 90.0:
                raise TruthError(f"truth {spec!r}: latitude {lat} out of range")
            return fixed_point(lat, lon, alt, f"surveyed point {lat:.8f}, {lon:.8f}, {alt:.3f} m")
        la, lo, al = ecef_to_geodetic(*values)
        return fixed_point(float(la), float(lo), float(al), f"surveyed point (ECEF) {rest}")
    if kind == "mean" and rest:
        epochs, _ = decode_session_file(_existing(rest))
        _, positions = epoch_positions(epochs)
        return mean_point(positions, f"mean of {rest}")
    path = _existing(spec)
    if _looks_like_csv(path):
        return _csv_truth(path)
    epochs, counters = decode_session_file(path)
    times, positions = epoch_positions(epochs)
    if times.size == 0:  # no dated fix: GGA sentences (a reference receiver's), or nothing
        return _gga_truth(path, session_start_s)
    order = np.argsort(times, kind="stable")
    c = counters
    return Truth(
        f"{path} ({times.size} epochs)",
        times[order],
        positions[order, 0],
        positions[order, 1],
        positions[order, 2],
        skipped=c.bad_checksums + c.unparsed,
    )


def _existing(path_text: str) -> Path:
    path = Path(path_text)
    if not path.is_file():
        raise TruthError(
            f"truth {path_text!r}: no such file (a truth is a file, fix:LAT,LON,HAE, "
            "ecef:X,Y,Z, mean or mean:FILE)"
        )
    return path


def _numbers(spec: str, text: str) -> tuple[float, float, float]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise TruthError(f"truth {spec!r}: expected three numbers separated by commas")
    return values[0], values[1], values[2]


def _looks_like_csv(path: Path) -> bool:
    head = read_session_bytes(path)[:4096].decode("utf-8", "replace")
    first = head.lstrip().splitlines()[0] if head.strip() else ""
    return "lat_deg" in first and "," in first


def _csv_time_s(row: dict[str, str]) -> float:
    if row.get("time_s"):
        return float(row["time_s"])
    text = row["time_iso"].strip().replace("Z", "+00:00")
    when = dt.datetime.fromisoformat(text)
    if when.tzinfo is None:
        when = when.replace(tzinfo=dt.UTC)
    return when.timestamp()


def _csv_truth(path: Path) -> Truth:
    text = read_session_bytes(path).decode("utf-8", "replace")
    reader = csv.DictReader(io.StringIO(text))
    columns = set(reader.fieldnames or ())
    missing = [c for c in CSV_POSITION_COLUMNS if c not in columns]
    if missing or not columns & {"time_iso", "time_s"}:
        need = ", ".join([*missing, *([] if columns & {"time_iso", "time_s"} else ["time_iso"])])
        raise TruthError(f"{path}: CSV truth needs the columns {need} (has {sorted(columns)})")
    rows: list[tuple[float, float, float, float]] = []
    skipped = 0
    for row in reader:
        try:
            values = (_csv_time_s(row), *(float(row[c]) for c in CSV_POSITION_COLUMNS))
        except (ValueError, TypeError, KeyError, AttributeError):
            skipped += 1
            continue
        if not all(math.isfinite(v) for v in values):
            skipped += 1
            continue
        rows.append((values[0], values[1], values[2], values[3]))
    if skipped:
        log.warning("%s: skipped %d unreadable rows", path, skipped)
    return _series(f"{path} ({len(rows)} rows)", rows, skipped)


def _series(description: str, rows: list[tuple[float, float, float, float]], skipped: int) -> Truth:
    if not rows:
        raise TruthError(f"{description}: no usable position")
    a = np.array(sorted(rows), dtype=np.float64)
    return Truth(description, a[:, 0], a[:, 1], a[:, 2], a[:, 3], skipped)


def _gga_truth(path: Path, session_start_s: float | None) -> Truth:
    """GGA sentences dated from the session's start (see the module docstring)."""
    if session_start_s is None:
        raise TruthError(f"{path}: GGA without dates needs the session's date to be dated")
    framer = Framer()
    frames = framer.feed(read_session_bytes(path)) + framer.flush()
    skipped = 0
    tod_rows: list[tuple[float, float, float, float]] = []
    for frame in frames:
        if frame.protocol != "nmea":
            continue
        try:
            record = parse_sentence(frame.payload)
        except MarkovGpsError:
            skipped += 1
            continue
        if not isinstance(record, NmeaPosition) or record.sentence not in {"GGA", "GNS"}:
            continue
        height = record.alt_hae_m
        if height is None and record.alt_msl_m is not None and record.geoid_sep_m is not None:
            height = record.alt_msl_m + record.geoid_sep_m
        if (
            not record.valid
            or record.tod_ms is None
            or record.lat_deg is None
            or record.lon_deg is None
            or height is None
        ):
            continue
        tod_rows.append((record.tod_ms / 1000.0, record.lat_deg, record.lon_deg, height))
    skipped += framer.stats.bad_checksums
    if skipped:
        log.info("%s: %d sentences skipped (bad checksum or unreadable)", path, skipped)
    if not tod_rows:
        raise TruthError(
            f"{path}: no dated fix, and no GGA sentence with a fix and an ellipsoidal height"
        )
    midnight = math.floor(session_start_s / DAY_S) * DAY_S
    first_tod = tod_rows[0][0]
    day = min((-1, 0, 1), key=lambda d: abs(midnight + d * DAY_S + first_tod - session_start_s))
    rows: list[tuple[float, float, float, float]] = []
    previous = first_tod
    for tod, lat, lon, alt in tod_rows:
        if tod < previous - DAY_S / 2:
            day += 1
        previous = tod
        rows.append((midnight + day * DAY_S + tod, lat, lon, alt))
    return _series(f"{path} ({len(rows)} GGA, dated from the session)", rows, skipped)
