"""RTKLIB solution files (``.pos``; rtkrcv's and rnx2rtkp's text output) to epochs.

A solution file is ``%`` header lines, the last of which names the columns, then one line
per epoch::

    %  GPST                  latitude(deg) longitude(deg)  height(m)   Q  ns   sdn(m) ...
    2023/07/11 06:04:30.000   35.165393934  136.881442407    39.6452   5  20   3.4239 ...

What is read (the columns are found by their names, in any order; unknown ones ignored):

* **time**: the first column's label is the time system: ``GPST`` (UTC = GPST minus the
  GPS-UTC leap seconds of :mod:`.gpstime`), ``UTC``, or ``JST`` (UTC + 9 h); the value is
  ``yyyy/mm/dd hh:mm:ss.sss`` or ``week tow``;
* **position**: ``latitude(deg) longitude(deg) height(m)`` (``latitude(d'")`` as degrees,
  minutes, seconds too), the height ellipsoidal unless the header says
  ``height=.../geodetic`` (then it is MSL); or ``x-ecef(m) y-ecef(m) z-ecef(m)``; or
  ``e-baseline(m) n-baseline(m) u-baseline(m)`` from the header's ``ref pos``
  (latitude, longitude, ellipsoidal height);
* **quality** ``Q``: 1 fix -> RTK fixed, 2 float -> RTK float, 3 SBAS and 4 DGPS -> DGPS,
  5 single -> autonomous, 6 PPP -> DGPS (a corrected solution, decimetres), 0 -> no fix;
  ``ns`` -> satellites used;
* **sigmas**: ``sdn sde sdu`` (or ``sdx sdy sdz`` with ``sdxy sdyz sdzx``, rotated into
  east/north/up; RTKLIB writes a covariance c as sign(c) sqrt(|c|)) -> the epoch's
  receiver sigmas (north, east, up 1-sigma, m);
* **velocity**: ``vn ve vu`` (m/s; or ``vx vy vz`` in ECEF, rotated) -> ``vel_enu_mps``.

:class:`PosDecoder` is incremental (bytes in any pieces) and never raises on bad input: a
line that cannot be read is counted in :attr:`PosDecoder.bad_lines` and skipped.
:func:`looks_like_pos` tells such a stream from a receiver's by its first bytes, so the
stream decoder (:mod:`.decoder`) hands it over here.
"""

from __future__ import annotations

import calendar
import logging
import math
import re
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from markovgps.core.frames import (
    LocalFrame,
    ecef_to_geodetic_scalar,
    enu_rotation,
)

from .epoch import Epoch, FixMode, FixStatus, ReceiverSigmas
from .gpstime import GPS_EPOCH_UNIX_S, gps_to_unix_s, leap_seconds_at_gps

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
_Value = Callable[[str], float | None]

PROTOCOL = "rtklib-pos"
MAX_LINE_BYTES = 1024
JST_OFFSET_S = 9 * 3600.0

Q_STATUS = {
    1: FixStatus.RTK_FIXED,
    2: FixStatus.RTK_FLOAT,
    3: FixStatus.DGPS,
    4: FixStatus.DGPS,
    5: FixStatus.AUTONOMOUS,
    6: FixStatus.DGPS,
}
TIME_SYSTEMS = ("GPST", "UTC", "JST")
_DMS = re.compile(r"\(d'")
_REF_POS = re.compile(r"^%\s*ref pos\s*:\s*(.*)$")


def looks_like_pos(head: bytes) -> bool:
    """True when ``head``, the first bytes of a stream, start an RTKLIB solution file."""
    text = head.lstrip(b"\r\n\t ")
    return text.startswith(b"%") and (len(text) < 2 or text[1:2] in b" \t\r\n")


@dataclass(frozen=True, slots=True)
class _Columns:
    """Where each quantity is, as token indices of a data line (after the two time tokens)."""

    names: tuple[str, ...]
    widths: tuple[int, ...]

    def index(self, name: str) -> int | None:
        """The first token index of column ``name`` (None when absent)."""
        try:
            k = self.names.index(name)
        except ValueError:
            return None
        return 2 + sum(self.widths[:k])

    @property
    def tokens(self) -> int:
        return 2 + sum(self.widths)


def _column_names(label_line: str) -> tuple[str, _Columns] | None:
    """(time system, columns) of a column-label line, or None when it is not one."""
    words = label_line.lstrip("%").split()
    if not words or words[0] not in TIME_SYSTEMS:
        return None
    names = tuple(w.split("(")[0] for w in words[1:])
    widths = tuple(3 if _DMS.search(w) else 1 for w in words[1:])
    return words[0], _Columns(names, widths)


def _angle_deg(tokens: list[str], k: int, dms: bool) -> float:
    if not dms:
        return float(tokens[k])
    d, m, s = (float(v) for v in tokens[k : k + 3])
    sign = -1.0 if tokens[k].lstrip().startswith("-") else 1.0
    return sign * (abs(d) + m / 60.0 + s / 3600.0)


def _signed_sq(v: float) -> float:
    """RTKLIB writes a covariance c as sign(c) sqrt(|c|): back to c."""
    return math.copysign(v * v, v)


class PosDecoder:
    """Lines of an RTKLIB solution file in, epochs out (see the module docstring)."""

    def __init__(self, device: str) -> None:
        self.device = device
        self.bad_lines = 0
        self.header: list[str] = []
        self.time_system = "GPST"
        self._columns: _Columns | None = None
        self._msl = False
        self._ref: LocalFrame | None = None
        self._buf = b""

    def feed(self, chunk: bytes) -> list[Epoch]:
        """The epochs whose lines ``chunk`` completes."""
        self._buf += chunk
        *lines, self._buf = self._buf.split(b"\n")
        if len(self._buf) > MAX_LINE_BYTES:
            self.bad_lines += 1
            self._buf = b""
        return [e for e in map(self._line, lines) if e is not None]

    def flush(self) -> list[Epoch]:
        """The last line, when the stream ends without a line end."""
        rest, self._buf = self._buf, b""
        epoch = self._line(rest)
        return [] if epoch is None else [epoch]

    def _line(self, raw: bytes) -> Epoch | None:
        text = raw.decode("ascii", "replace").strip()
        if not text:
            return None
        if text.startswith("%"):
            self._header_line(text)
            return None
        try:
            return self._epoch(text.split())
        except (ValueError, IndexError, OverflowError) as exc:
            self.bad_lines += 1
            log.debug("%s: solution line skipped (%s): %r", self.device, exc, text[:80])
            return None

    def _header_line(self, text: str) -> None:
        self.header.append(text)
        labels = _column_names(text)
        if labels is not None:
            self.time_system, self._columns = labels
            return
        if "height=" in text:
            height_kind = text.split("height=", 1)[1].split(",", maxsplit=1)[0]
            self._msl = "geodetic" in height_kind
        ref = _REF_POS.match(text)
        if ref:
            values = ref.group(1).split()
            try:
                if len(values) == 3:
                    self._ref = LocalFrame(*(float(v) for v in values))
            except ValueError:
                log.warning("%s: unreadable ref pos %r", self.device, text)

    def _time_s(self, tokens: list[str]) -> float:
        first, second = tokens[0], tokens[1]
        if "/" in first:
            y, mo, d = (int(v) for v in first.split("/"))
            hh, mm, ss = second.split(":")
            calendar_s = calendar.timegm((y, mo, d, int(hh), int(mm), 0)) + float(ss)
        else:  # GPS week and time of week: GPST by definition
            return gps_to_unix_s(int(first), float(second))
        if self.time_system == "GPST":
            return calendar_s - leap_seconds_at_gps(calendar_s - GPS_EPOCH_UNIX_S)
        if self.time_system == "JST":
            return calendar_s - JST_OFFSET_S
        return calendar_s

    def _epoch(self, tokens: list[str]) -> Epoch:
        cols = self._columns
        if cols is None:
            raise ValueError("a solution line before the column header")
        if len(tokens) < cols.tokens:
            raise ValueError(f"{len(tokens)} fields, the header names {cols.tokens}")
        time_s = self._time_s(tokens)

        def value(name: str) -> float | None:
            k = cols.index(name)
            return None if k is None else float(tokens[k])

        q = value("Q")
        quality = 5 if q is None else int(q)
        ns = value("ns")
        lat = lon = hae = msl = None
        rot: FloatArray | None = None
        k_lat = cols.index("latitude")
        k_lon = cols.index("longitude")
        k_x = cols.index("x-ecef")
        k_e = cols.index("e-baseline")
        if k_lat is not None and k_lon is not None:
            dms = cols.widths[cols.names.index("latitude")] == 3
            lat = _angle_deg(tokens, k_lat, dms)
            lon = _angle_deg(tokens, k_lon, dms)
            height = value("height")
            if self._msl:
                msl = height
            else:
                hae = height
        elif k_x is not None:
            x, y, z = (float(v) for v in tokens[k_x : k_x + 3])
            lat, lon, hae = ecef_to_geodetic_scalar(x, y, z)
            rot = enu_rotation(lat, lon)
        elif k_e is not None:
            if self._ref is None:
                raise ValueError("baseline solutions need the header's ref pos")
            e, n, u = (float(v) for v in tokens[k_e : k_e + 3])
            lat, lon, hae = self._ref.geodetic_of(e, n, u)
        else:
            raise ValueError("no position columns in the header")
        if not (math.isfinite(lat) and math.isfinite(lon) and -90.0 <= lat <= 90.0):
            raise ValueError(f"latitude {lat}")
        sigmas = self._sigmas(value, rot)
        vel = self._velocity(value, rot)
        status = Q_STATUS.get(quality, FixStatus.UNKNOWN)
        return Epoch(
            device=self.device,
            time_s=time_s,
            mode=FixMode.NO_FIX if quality == 0 else FixMode.FIX_3D,
            status=status,
            lat_deg=lat,
            lon_deg=lon,
            alt_hae_m=hae,
            alt_msl_m=msl,
            vel_enu_mps=vel,
            satellites_used=None if ns is None else int(ns),
            sigmas=sigmas,
            protocol=PROTOCOL,
        )

    @staticmethod
    def _sigmas(value: _Value, rot: FloatArray | None) -> ReceiverSigmas | None:
        if rot is None:
            sdn, sde, sdu = value("sdn"), value("sde"), value("sdu")
            if sdn is None and sde is None and sdu is None:
                return None
            return ReceiverSigmas(lat_m=sdn, lon_m=sde, alt_m=sdu)
        sd = [value(n) for n in ("sdx", "sdy", "sdz", "sdxy", "sdyz", "sdzx")]
        if any(v is None for v in sd[:3]):
            return None
        sx, sy, sz = sd[0] or 0.0, sd[1] or 0.0, sd[2] or 0.0
        cxy, cyz, czx = (_signed_sq(v or 0.0) for v in sd[3:])
        cov = np.array([[sx * sx, cxy, czx], [cxy, sy * sy, cyz], [czx, cyz, sz * sz]])
        enu = np.sqrt(np.maximum(np.diag(rot @ cov @ rot.T), 0.0))
        return ReceiverSigmas(lat_m=float(enu[1]), lon_m=float(enu[0]), alt_m=float(enu[2]))

    @staticmethod
    def _velocity(value: _Value, rot: FloatArray | None) -> tuple[float, float, float] | None:
        if rot is None:
            vn, ve, vu = value("vn"), value("ve"), value("vu")
            if vn is None or ve is None or vu is None:
                return None
            return (ve, vn, vu)
        vx, vy, vz = value("vx"), value("vy"), value("vz")
        if vx is None or vy is None or vz is None:
            return None
        e, n, u = (float(v) for v in rot @ np.array([vx, vy, vz]))
        return (e, n, u)
