"""An upstream gpsd as a source of epochs (``gpsd://host:port``).

Connects over TCP (reconnecting with back-off), sends
``?WATCH={"enable":true,"json":true}`` after every connect, and turns gpsd's reports into
:class:`~markovgps.drivers.epoch.Epoch` values:

* gpsd sends several TPVs per receiver epoch as data dribbles in; the last one for a given
  ``time`` is the most complete. So a TPV is held until a TPV with another ``time`` arrives
  or the stream has been quiet for ``settle_s`` (gpsd sends TPV, GST and SKY as one burst),
  and only then delivered, merged with the GST and SKY of the same time;
* TPV members map one to one: time (ISO-8601 -> POSIX s), mode, status (absent with a fix
  means 1 "GPS", as gpsd omits 0 and 1), lat, lon, altHAE, altMSL, geoidSep, speed, track,
  climb, velN/velE/velD -> ``vel_enu_mps``;
* sigmas: GST (rms, major, minor, orient, lat, lon, alt) when a GST of the same time came;
  otherwise TPV epy/epx/epv, which gpsd means as ~95 % bounds, divided by 1.96 to give 1-sigma
  north/east/up (their meaning is receiver dependent: a rough scale, not a calibrated sigma);
* SKY gives the DOPs and the number of satellites used (uSat, or the count of ``used``).

``fileno()`` is None: delivery depends on a settle timer, so run ``read`` in a thread.
"""

from __future__ import annotations

import collections
import datetime as dt
import json
import logging
import math
import time
from collections.abc import Mapping
from typing import Any

from ..epoch import Dops, Epoch, FixMode, FixStatus, ReceiverSigmas
from .base import EpochSource
from .reconnect import DEFAULT_BACKOFF, Backoff, ReconnectingSource, StateCallback
from .tcp import TcpSource
from .uri import GpsdSettings, TcpSettings

log = logging.getLogger(__name__)

MAX_LINE_BYTES = 1 << 16  # gpsd's longest reports (SKY with many satellites) are a few KiB
SIGMA_PER_95_PERCENT = 1.96


class GpsdSource(EpochSource):
    """Epochs from an upstream gpsd's JSON reports."""

    def __init__(
        self,
        settings: GpsdSettings,
        backoff: Backoff = DEFAULT_BACKOFF,
        on_state: StateCallback | None = None,
        settle_s: float = 0.2,
    ) -> None:
        host = f"[{settings.host}]" if ":" in settings.host else settings.host
        self._name = f"gpsd://{host}:{settings.port}"
        watch: dict[str, Any] = {"enable": True, "json": True}
        if settings.device:
            watch["device"] = settings.device
        self.watch_command = f"?WATCH={json.dumps(watch, separators=(',', ':'))}\n".encode()
        tcp = TcpSource(TcpSettings(settings.host, settings.port, settings.connect_timeout_s))
        self._conn = ReconnectingSource(tcp, [self.watch_command], backoff, on_state)
        self._settle_s = settle_s
        self._buf = bytearray()
        self._ready: collections.deque[Epoch] = collections.deque()
        self._held: Mapping[str, Any] | None = None
        self._held_at_s = 0.0
        self._gst: Mapping[str, Any] | None = None
        self._sky: Mapping[str, Any] | None = None
        self.bad_lines = 0

    @property
    def path(self) -> str:
        return self._name

    @property
    def connected(self) -> bool:
        return self._conn.connected

    def open(self) -> None:
        self._conn.open()

    def close(self) -> None:
        self._conn.close()
        self._buf.clear()

    def write(self, data: bytes) -> None:
        """Send a raw gpsd command (e.g. ``?POLL;``)."""
        self._conn.write(data)

    def read(self, timeout_s: float) -> Epoch | None:
        deadline_s = time.monotonic() + timeout_s
        while True:
            now_s = time.monotonic()
            if (
                not self._ready
                and self._held is not None
                and now_s - self._held_at_s >= self._settle_s
            ):
                self._release_held()
            if self._ready:
                return self._ready.popleft()
            remaining_s = deadline_s - now_s
            if remaining_s <= 0.0:
                return None
            if self._held is not None:
                remaining_s = min(remaining_s, self._held_at_s + self._settle_s - now_s)
            chunk = self._conn.read(max(0.0, remaining_s))
            if chunk is None:
                if not self._conn.connected:
                    self._buf.clear()  # a torn line from the old connection
                continue
            self._feed(chunk.data)

    def _feed(self, data: bytes) -> None:
        self._buf += data
        while True:
            end = self._buf.find(b"\n")
            if end < 0:
                if len(self._buf) > MAX_LINE_BYTES:
                    self.bad_lines += 1
                    self._buf.clear()
                return
            line = bytes(self._buf[:end]).strip()
            del self._buf[: end + 1]
            if line:
                self._line(line)

    def _line(self, line: bytes) -> None:
        try:
            report = json.loads(line)
        except ValueError:
            self.bad_lines += 1
            return
        if not isinstance(report, dict):
            self.bad_lines += 1
            return
        kind = report.get("class")
        now_s = time.monotonic()
        if kind == "TPV":
            if self._held is not None and self._held.get("time") != report.get("time"):
                self._release_held()
            self._held = report
            self._held_at_s = now_s
        elif kind in ("GST", "SKY"):
            if kind == "GST":
                self._gst = report
            else:
                self._sky = report
            if self._held is not None:
                self._held_at_s = now_s
        elif kind == "DEVICE" and "activated" in report:
            log.info(
                "upstream %s: device %s activated=%s",
                self._name,
                report.get("path"),
                report.get("activated"),
            )

    def _release_held(self) -> None:
        held, self._held = self._held, None
        if held is not None:
            self._ready.append(tpv_to_epoch(held, self._name, self._gst, self._sky))


def _number(report: Mapping[str, Any], key: str) -> float | None:
    value = report.get(key)
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    number = float(value)
    return number if math.isfinite(number) else None


def parse_gpsd_time(text: object) -> float | None:
    """gpsd's ISO-8601 UTC time (``2005-06-08T10:34:48.283Z``) as POSIX seconds, or None."""
    if not isinstance(text, str) or not text:
        return None
    try:
        stamp = dt.datetime.fromisoformat(text)
    except ValueError:
        return None
    if stamp.tzinfo is None:
        stamp = stamp.replace(tzinfo=dt.UTC)
    return stamp.timestamp()


def _enum_value(enum_type: type[FixMode] | type[FixStatus], value: object) -> int | None:
    if isinstance(value, int) and not isinstance(value, bool):
        try:
            return int(enum_type(value))
        except ValueError:
            return None
    return None


def tpv_to_epoch(
    tpv: Mapping[str, Any],
    device: str,
    gst: Mapping[str, Any] | None = None,
    sky: Mapping[str, Any] | None = None,
) -> Epoch:
    """One epoch from a gpsd TPV, with the GST and SKY of the same time when given."""
    time_s = parse_gpsd_time(tpv.get("time"))
    mode = FixMode(_enum_value(FixMode, tpv.get("mode")) or FixMode.UNKNOWN)
    status_value = _enum_value(FixStatus, tpv.get("status"))
    if status_value is None:
        status = FixStatus.AUTONOMOUS if mode >= FixMode.FIX_2D else FixStatus.UNKNOWN
    else:
        status = FixStatus(status_value)
    vel_n, vel_e, vel_d = (_number(tpv, k) for k in ("velN", "velE", "velD"))
    vel = None
    if vel_n is not None and vel_e is not None and vel_d is not None:
        vel = (vel_e, vel_n, -vel_d)
    sigmas = _gst_sigmas(gst) if gst is not None and gst.get("time") == tpv.get("time") else None
    if sigmas is None:
        sigmas = _tpv_sigmas(tpv)
    dops, used = (None, None)
    if sky is not None and sky.get("time") in (None, tpv.get("time")):
        dops, used = _sky(sky)
    return Epoch(
        device=device,
        time_s=time_s,
        mode=mode,
        status=status,
        lat_deg=_number(tpv, "lat"),
        lon_deg=_number(tpv, "lon"),
        alt_hae_m=_number(tpv, "altHAE"),
        alt_msl_m=_number(tpv, "altMSL"),
        geoid_sep_m=_number(tpv, "geoidSep"),
        speed_mps=_number(tpv, "speed"),
        track_deg=_number(tpv, "track"),
        climb_mps=_number(tpv, "climb"),
        vel_enu_mps=vel,
        satellites_used=used,
        dops=dops,
        sigmas=sigmas,
        protocol="gpsd",
    )


def _tpv_sigmas(tpv: Mapping[str, Any]) -> ReceiverSigmas | None:
    epx, epy, epv = (_number(tpv, k) for k in ("epx", "epy", "epv"))
    if epx is None and epy is None and epv is None:
        return None
    return ReceiverSigmas(
        lat_m=None if epy is None else epy / SIGMA_PER_95_PERCENT,
        lon_m=None if epx is None else epx / SIGMA_PER_95_PERCENT,
        alt_m=None if epv is None else epv / SIGMA_PER_95_PERCENT,
    )


def _gst_sigmas(gst: Mapping[str, Any]) -> ReceiverSigmas | None:
    values = {k: _number(gst, k) for k in ("rms", "major", "minor", "orient", "lat", "lon", "alt")}
    if all(v is None for v in values.values()):
        return None
    return ReceiverSigmas(
        rms_m=values["rms"],
        major_m=values["major"],
        minor_m=values["minor"],
        orient_deg=values["orient"],
        lat_m=values["lat"],
        lon_m=values["lon"],
        alt_m=values["alt"],
    )


def _sky(sky: Mapping[str, Any]) -> tuple[Dops | None, int | None]:
    values = {k: _number(sky, k) for k in ("hdop", "vdop", "pdop", "tdop", "gdop")}
    dops = None if all(v is None for v in values.values()) else Dops(**values)
    used = sky.get("uSat")
    if not isinstance(used, int) or isinstance(used, bool):
        sats = sky.get("satellites")
        used = (
            sum(1 for s in sats if isinstance(s, dict) and s.get("used") is True)
            if isinstance(sats, list)
            else None
        )
    return dops, used
