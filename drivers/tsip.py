"""Trimble TSIP (v0 and v1) decoder: framed packets -> epochs and skies.

The framer (:mod:`.framing`) has already unstuffed and validated each packet (ID and length
for v0, length and XOR checksum for v1). This module reads the position/velocity/time
packets of the Lassen, Resolution/SMT 360 and RES 720 families and groups them into one
epoch per receiver time tag. Offsets below count data bytes after the packet ID;
multi-byte values are big-endian, floats IEEE-754.

Decoded (TSIP v0):

* 0x41 GPS time: week and GPS-UTC offset (not the time of a fix, so not a time tag)
* 0x46 health (status byte not 0 -> status unknown), 0x82 DGPS mode (3 -> DGPS)
* 0x4A single-precision LLA (radians, metres, time of fix), 0x84 double-precision LLA;
  the height is above the ellipsoid unless 0x55 said "MSL"
* 0x55 I/O options (height reference), 0x56 ENU velocity (m/s, time of fix)
* 0x6C / 0x6D satellite selection: fix dimension, PDOP/HDOP/VDOP/TDOP, satellites used
* 0x8F-20 last fix with extra information (semicircles, mm, scaled velocities, week, leap)
* 0x8F-23 compact super packet (Copernicus): the same fix in 29 bytes
* 0x8F-AB primary timing (time of week s, week, leap), 0x8F-AC supplemental timing
  (receiver mode, decoding status, LLA in radians/metres HAE)

Decoded (TSIP v1, RES 720): 0xA1-00 timing (week, time of week, UTC offset), 0xA1-11
position (LLA or ECEF, HAE or MSL, ENU velocity, fix type, surveyed flag), 0xA2-00
satellites (one per packet), 0xA3-11 receiver status (DOPs, status). As gpsd reads 0xA3-11:
status 1 and 255 (time fix, OD mode) make the fix 3-D, and a PDOP over 10 means dead
reckoning (status 5; the receiver keeps sending positions, served as fixes). gpsd's status
0 -> 2-D is not followed: a 3-D fix from 0xA1-11 stays 3-D.

Ignored: everything else (versions, configuration replies, alarms, raw measurements 0x5A,
ECEF fixes 0x42/0x83, tracking status 0x5C/0x5D, ephemerides). A packet of a decoded type
that is too short is counted in :attr:`TsipDecoder.unparsed`.

Time: GPS week + time of week -> UTC with the receiver's GPS-UTC offset (0x41, 8F-20,
8F-AB, A1-00) or, before the receiver has said, the table in :mod:`.gpstime`. A week that
lies before the receiver's leap-second count allows (a firmware week-rollover bug, as
gpsd fixes for 0x8F-20) is moved on by 1024-week steps; with a date hint the week is
resolved to the one nearest the hint.

Positions in semicircles (0x8F-20) are scaled by 180 / 2^31 degrees; gpsd uses
180 / (2^31 - 1), so its printed 9th decimal can differ (by at most 2.5e-8 degrees, 3 mm).

Epoch assembly: packets with a time of fix (8F-20, 8F-23, 4A, 84, 56, 8F-AB, A1-00) carry the
tag; the others join the current tag. A new tag starts a new cycle, and the packet type
seen last in the previous cycle (once) is learned as the cycle ender, so the epoch is
emitted as soon as the ender arrives, or at the next tag / :meth:`TsipDecoder.flush`.
"""

from __future__ import annotations

import logging
import math
import struct
from dataclasses import dataclass, field
from datetime import date

from .epoch import Discards, Dops, Epoch, FixMode, FixStatus
from .framing import Frame, Protocol
from .gpstime import (
    GPS_EPOCH_UNIX_S,
    LEAP_SECONDS,
    SECONDS_PER_WEEK,
    gps_to_unix_s,
    resolve_week_rollover,
)
from .sky import Satellite, Sky

log = logging.getLogger(__name__)

SEMICIRCLE_DEG = 180.0 / 2**31
MAX_CYCLE_KEYS = 100
SAME_TAG_S = 0.005
# A TSIP v1 status (0xA3-11) PDOP above this means the receiver is dead reckoning (as gpsd).
DEAD_RECKONING_PDOP = 10.0
_F32x5 = struct.Struct(">5f")
_F32x4 = struct.Struct(">4f")
_LLA_DP = struct.Struct(">4df")
_8F20 = struct.Struct(">BBhhhIiIiBBBBBBH")  # subcode .. week (offsets 0-31)
_8F23 = struct.Struct(">BIHBBiIihhh")  # subcode .. up velocity (offsets 0-26)
_8FAB = struct.Struct(">BIHhB")
_A100 = struct.Struct(">IHBBBBBHBBBh")
_A111 = struct.Struct(">BBddd6f")
_A200 = struct.Struct(">BBBfffII")
_A311 = struct.Struct(">BBB5f")

# 0x6C/0x6D fix dimension (low 3 bits) -> (mode, status); others mean no fix.
_DIMENSION = {
    1: (FixMode.FIX_3D, FixStatus.TIME_ONLY),  # clock-only fix (surveyed in)
    3: (FixMode.FIX_2D, FixStatus.AUTONOMOUS),
    4: (FixMode.FIX_3D, FixStatus.AUTONOMOUS),
    5: (FixMode.FIX_3D, FixStatus.TIME_ONLY),  # overdetermined clock
}
# 0x8F-AC receiver mode (low 3 bits) -> mode; 0 (automatic) depends on the decoding status.
_AC_MODE = {
    1: FixMode.FIX_3D,  # single-satellite time
    3: FixMode.FIX_2D,
    4: FixMode.FIX_3D,
    6: FixMode.FIX_2D,  # clock hold 2D
    7: FixMode.FIX_3D,  # overdetermined clock
}


@dataclass(slots=True)
class _Cycle:
    """What the packets of one time tag said."""

    gps_s: float  # GPS seconds since the GPS epoch
    mode: FixMode | None = None
    status: FixStatus | None = None
    lat_deg: float | None = None
    lon_deg: float | None = None
    alt_hae_m: float | None = None
    alt_msl_m: float | None = None
    vel_enu_mps: tuple[float, float, float] | None = None
    satellites_used: int | None = None
    dops: Dops | None = None
    used_prns: tuple[int, ...] = ()
    satellites: list[Satellite] = field(default_factory=list)
    protocol: str = "tsip"


class TsipDecoder:
    """TSIP v0/v1 packets of one device -> epochs (and skies)."""

    def __init__(self, device: str, date_hint: date | None = None) -> None:
        self.device = device
        self._hint_unix_s = _unix_of(date_hint) if date_hint is not None else None
        self.unparsed = 0
        self.discards = Discards()
        self._week: int | None = None  # full GPS week, from 0x41 / 8F-20 / 8F-AB / A1-00
        self._leap_s: int | None = None  # GPS - UTC from the receiver
        self._alt_is_msl = False  # 0x55 position option: heights above MSL
        self._cycle: _Cycle | None = None
        self._emitted_s: float | None = None  # time tag of the last epoch emitted
        self._cycle_keys: list[str] = []
        self.late_packets = 0  # time-tagged packets for an epoch already emitted
        self.ender: str | None = None

    def set_date_hint(self, date_hint: date) -> None:
        """Resolve 10-bit GPS weeks near ``date_hint`` (a log's ``# Date:``)."""
        self._hint_unix_s = _unix_of(date_hint)

    # -- input -----------------------------------------------------------------------------

    def add(self, frame: Frame) -> list[Epoch | Sky]:
        """Decode one framed packet; the epochs (and skies) it completes."""
        payload = frame.payload
        out: list[Epoch | Sky] = []
        try:
            if frame.protocol is Protocol.TSIP1:
                key = f"{payload[0]:02X}-{payload[1]:02X}"
                self._tsip1(payload, out)
            else:
                key = f"{payload[0]:02X}" + (f"-{payload[1]:02X}" if payload[0] == 0x8F else "")
                self._tsip0(payload, out)
        except (struct.error, IndexError, ValueError) as exc:
            self.unparsed += 1
            log.debug("%s: TSIP packet %s skipped: %s", self.device, payload[:2].hex(), exc)
            return out
        if len(self._cycle_keys) < MAX_CYCLE_KEYS:
            self._cycle_keys.append(key)
        if key == self.ender and self._cycle is not None:
            self._emit(out)
        return out

    def flush(self) -> list[Epoch | Sky]:
        """Emit the pending epoch (end of stream or timeout)."""
        out: list[Epoch | Sky] = []
        self._emit(out)
        return out

    # -- cycle bookkeeping -----------------------------------------------------------------

    def _tag(self, gps_s: float, out: list[Epoch | Sky], protocol: str) -> _Cycle:
        """The cycle for time tag ``gps_s``, starting a new one (and emitting) if needed."""
        cycle = self._cycle
        if cycle is not None and abs(cycle.gps_s - gps_s) <= SAME_TAG_S:
            return cycle
        if self._emitted_s is not None and abs(self._emitted_s - gps_s) <= SAME_TAG_S:
            self.late_packets += 1  # that epoch is out already: one epoch per time tag
            return _Cycle(gps_s, protocol=protocol)  # detached: its data is dropped
        keys = self._cycle_keys
        for key in reversed(keys):
            if keys.count(key) == 1:
                if key != self.ender:
                    log.debug("%s: TSIP cycle ender is now %s", self.device, key)
                self.ender = key
                break
        keys.clear()
        self._emit(out)
        self._cycle = _Cycle(gps_s, protocol=protocol)
        return self._cycle

    def _emit(self, out: list[Epoch | Sky]) -> None:
        cycle = self._cycle
        self._cycle = None
        if cycle is None:
            return
        self._emitted_s = cycle.gps_s
        if cycle.lat_deg is None and cycle.mode is None:
            return
        time_s = self._utc(cycle.gps_s)
        mode = cycle.mode if cycle.mode is not None else FixMode.UNKNOWN
        has_fix = mode >= FixMode.FIX_2D and cycle.lat_deg is not None
        status = cycle.status if cycle.status is not None else FixStatus.UNKNOWN
        epoch = Epoch(
            device=self.device,
            time_s=time_s,
            mode=mode,
            status=status if has_fix else FixStatus.UNKNOWN,
            lat_deg=cycle.lat_deg if has_fix else None,
            lon_deg=cycle.lon_deg if has_fix else None,
            alt_hae_m=cycle.alt_hae_m if has_fix and mode == FixMode.FIX_3D else None,
            alt_msl_m=cycle.alt_msl_m if has_fix and mode == FixMode.FIX_3D else None,
            vel_enu_mps=cycle.vel_enu_mps if has_fix else None,
            satellites_used=cycle.satellites_used,
            dops=cycle.dops,
            discards=self.discards,
            protocol=cycle.protocol,
        )
        out.append(epoch)
        if cycle.satellites:
            used = set(cycle.used_prns)
            satellites = tuple(
                s
                if s.used or s.prn not in used
                else Satellite(s.gnss, s.prn, s.elevation_deg, s.azimuth_deg, s.snr_dbhz, True)
                for s in cycle.satellites
            )
            out.append(
                Sky(self.device, time_s, satellites, cycle.dops, cycle.satellites_used, "tsip")
            )

    # -- time -------------------------------------------------------------------------------

    def _full_week(self, week: int, leap_s: int | None) -> int:
        if self._hint_unix_s is not None:
            return resolve_week_rollover(week % 1024, self._hint_unix_s)
        if leap_s is not None:
            first_week = _first_week_with_leap(leap_s)
            while week < first_week:
                week += 1024
        return week

    def _utc(self, gps_s: float) -> float:
        week = int(gps_s // SECONDS_PER_WEEK)
        return gps_to_unix_s(week, gps_s - week * SECONDS_PER_WEEK, self._leap_s)

    def _gps_s(self, tow_s: float) -> float | None:
        """GPS seconds for a time of week of the current week (None before any week)."""
        if self._week is None or not math.isfinite(tow_s) or not 0 <= tow_s < SECONDS_PER_WEEK:
            return None
        return self._week * SECONDS_PER_WEEK + tow_s

    # -- TSIP v0 ----------------------------------------------------------------------------

    def _tsip0(self, payload: bytes, out: list[Epoch | Sky]) -> None:
        packet_id = payload[0]
        data = payload[1:]
        if packet_id == 0x41:
            tow_s, week, offset_s = struct.unpack(">fHf", data[:10])
            if offset_s > 10.0 and tow_s >= 0.0:
                self._leap_s = round(offset_s)
                self._week = self._full_week(week, self._leap_s)
        elif packet_id == 0x46:
            cycle = self._cycle
            if cycle is not None and data[0] != 0:
                cycle.status = FixStatus.UNKNOWN
        elif packet_id == 0x4A:
            lat_rad, lon_rad, alt_m, _bias_m, tof_s = _F32x5.unpack(data[:20])
            self._position(tof_s, math.degrees(lat_rad), math.degrees(lon_rad), alt_m, out)
        elif packet_id == 0x84:
            lat_rad, lon_rad, alt_m, _bias_m, tof_s = _LLA_DP.unpack(data[:36])
            self._position(tof_s, math.degrees(lat_rad), math.degrees(lon_rad), alt_m, out)
        elif packet_id == 0x55:
            self._alt_is_msl = bool(data[0] & 0x04)
        elif packet_id == 0x56:
            east, north, up, _rate, tof_s = _F32x5.unpack(data[:20])
            gps_s = self._gps_s(tof_s)
            if gps_s is not None:
                self._tag(gps_s, out, "tsip").vel_enu_mps = (east, north, up)
        elif packet_id in {108, 109}:
            self._selection(packet_id, data)
        elif packet_id == 0x82:
            cycle = self._cycle
            if cycle is not None and data[0] & 3 == 3:
                cycle.status = FixStatus.DGPS
        elif packet_id == 0x8F:
            subcode = data[0]
            if subcode == 0x20:
                self._last_fix_extra(data, out)
            elif subcode == 0x23:
                self._compact_fix(data, out)
            elif subcode == 0xAB:
                self._primary_timing(data, out)
            elif subcode == 0xAC:
                self._supplemental_timing(data)

    def _position(
        self, tof_s: float, lat_deg: float, lon_deg: float, alt_m: float, out: list[Epoch | Sky]
    ) -> None:
        gps_s = self._gps_s(tof_s)
        if gps_s is None:
            return  # no GPS week yet (gpsd waits for it too)
        cycle = self._tag(gps_s, out, "tsip")
        cycle.lat_deg, cycle.lon_deg = lat_deg, lon_deg
        if self._alt_is_msl:
            cycle.alt_msl_m = alt_m
        else:
            cycle.alt_hae_m = alt_m
        if cycle.mode is None:
            cycle.mode = FixMode.FIX_3D  # sent only with a fix; 0x6C/0x6D tell the dimension

    def _selection(self, packet_id: int, data: bytes) -> None:
        """0x6C / 0x6D: fix dimension, DOPs and the satellites used, for the current fix."""
        if packet_id == 0x6D:
            count = data[0] >> 4
            prns = tuple(abs(struct.unpack(">b", data[17 + i : 18 + i])[0]) for i in range(count))
        else:
            count = data[17]
            prns = tuple(data[18 : 18 + count])
        if len(prns) != count:
            raise ValueError("satellite list shorter than its count")
        pdop, hdop, vdop, tdop = _F32x4.unpack(data[1:17])
        cycle = self._cycle
        if cycle is None:
            return
        mode, status = _DIMENSION.get(data[0] & 7, (FixMode.NO_FIX, FixStatus.UNKNOWN))
        if packet_id == 0x6D and cycle.lat_deg is None:
            mode, status = FixMode.NO_FIX, FixStatus.UNKNOWN  # gpsd: no position, no fix
        if packet_id == 0x6C and data[0] & 8:
            status = FixStatus.TIME_ONLY  # surveyed in
        cycle.mode = mode
        if cycle.status is None or status != FixStatus.AUTONOMOUS:
            cycle.status = status
        cycle.satellites_used = count
        cycle.used_prns = prns
        cycle.dops = Dops(hdop=hdop, vdop=vdop, pdop=pdop, tdop=tdop)

    def _last_fix_extra(self, data: bytes, out: list[Epoch | Sky]) -> None:
        """0x8F-20: a complete fix (56 or 64 data bytes)."""
        if len(data) not in (56, 64):
            raise ValueError(f"8F-20 with {len(data)} bytes")
        (
            _,
            _r0,
            east,
            north,
            up,
            tow_ms,
            lat,
            lon,
            alt_mm,
            vel_scale,
            _r1,
            _datum,
            flags,
            n_sv,
            leap_s,
            week,
        ) = _8F20.unpack(data[:32])
        if leap_s > 10:
            self._leap_s = leap_s
        week = self._full_week(week, leap_s if leap_s > 10 else self._leap_s)
        self._week = week
        cycle = self._tag(week * SECONDS_PER_WEEK + tow_ms / 1000.0, out, "tsip")
        scale = 0.02 if vel_scale & 1 else 0.005
        if -0x8000 not in (east, north, up):
            cycle.vel_enu_mps = (east * scale, north * scale, up * scale)
        self._semicircle_fix(cycle, lat, lon, alt_mm, flags)
        cycle.satellites_used = n_sv

    def _compact_fix(self, data: bytes, out: list[Epoch | Sky]) -> None:
        """0x8F-23 compact super packet (Copernicus): a complete fix (29 or more data bytes).

        Time of week (ms), week, GPS-UTC offset, fix flags (bit 0: no fix, 1: DGPS, 2: 2-D,
        5: velocity scale 0.02 m/s instead of 0.005), latitude/longitude in semicircles, height
        above the ellipsoid in mm, ENU velocity in scale units.
        """
        if len(data) < 29:
            raise ValueError(f"8F-23 with {len(data)} bytes")
        _, tow_ms, week, leap_s, flags, lat, lon, alt_mm, east, north, up = _8F23.unpack(data[:27])
        if leap_s > 10:
            self._leap_s = leap_s
        self._week = self._full_week(week, self._leap_s)
        cycle = self._tag(self._week * SECONDS_PER_WEEK + tow_ms / 1000.0, out, "tsip")
        scale = 0.02 if flags & 0x20 else 0.005
        cycle.vel_enu_mps = (east * scale, north * scale, up * scale)
        self._semicircle_fix(cycle, lat, lon, alt_mm, flags)

    def _semicircle_fix(self, cycle: _Cycle, lat: int, lon: int, alt_mm: int, flags: int) -> None:
        """Position and fix flags of 0x8F-20 / 0x8F-23 (semicircles, mm above the ellipsoid)."""
        lon_deg = lon * SEMICIRCLE_DEG
        cycle.lat_deg = lat * SEMICIRCLE_DEG
        cycle.lon_deg = lon_deg - 360.0 if lon_deg > 180.0 else lon_deg
        cycle.alt_hae_m = alt_mm * 1e-3
        if flags & 0x01:
            cycle.mode, cycle.status = FixMode.NO_FIX, FixStatus.UNKNOWN
        else:
            cycle.mode = FixMode.FIX_2D if flags & 0x04 else FixMode.FIX_3D
            cycle.status = FixStatus.DGPS if flags & 0x02 else FixStatus.AUTONOMOUS

    def _primary_timing(self, data: bytes, out: list[Epoch | Sky]) -> None:
        """0x8F-AB: time of week (s), week, GPS-UTC offset."""
        _, tow_s, week, leap_s, _flags = _8FAB.unpack(data[:10])
        self._leap_s = leap_s
        self._week = self._full_week(week, leap_s)
        self._tag(self._week * SECONDS_PER_WEEK + tow_s, out, "tsip")

    def _supplemental_timing(self, data: bytes) -> None:
        """0x8F-AC: receiver mode, decoding status and the position (68 data bytes)."""
        if len(data) != 68:
            raise ValueError(f"8F-AC with {len(data)} bytes")
        cycle = self._cycle
        if cycle is None:
            return
        receiver_mode = data[1] & 7
        decoding = data[12]
        lat_rad, lon_rad, alt_m = struct.unpack(">3d", data[36:60])
        cycle.lat_deg, cycle.lon_deg = math.degrees(lat_rad), math.degrees(lon_rad)
        cycle.alt_hae_m = alt_m
        if receiver_mode == 0:
            if decoding == 0:
                mode = FixMode.FIX_3D
            elif decoding == 0x0B:
                mode = FixMode.FIX_2D
            else:
                mode = FixMode.NO_FIX
        else:
            mode = _AC_MODE.get(receiver_mode, FixMode.NO_FIX)
        cycle.mode = mode
        if decoding != 0:
            cycle.status = FixStatus.UNKNOWN
        elif receiver_mode == 7:
            cycle.status = FixStatus.TIME_ONLY  # overdetermined clock: position held
        elif cycle.status is None:
            cycle.status = FixStatus.AUTONOMOUS

    # -- TSIP v1 ----------------------------------------------------------------------------

    def _tsip1(self, payload: bytes, out: list[Epoch | Sky]) -> None:
        if payload[4] != 2:
            return  # a query or a command echo, not a report
        packet = (payload[0] << 8) | payload[1]
        data = payload[5:-1]
        if packet == 0xA100:
            tow_s, week, *_, offset_s = _A100.unpack(data[:18])
            self._leap_s = offset_s
            self._week = self._full_week(week, offset_s)
            self._tag(self._week * SECONDS_PER_WEEK + tow_s, out, "tsip1")
        elif packet == 0xA111:
            self._tsip1_position(data)
        elif packet == 0xA200:
            self._tsip1_satellite(data)
        elif packet == 0xA311:
            self._tsip1_status(data)

    def _tsip1_position(self, data: bytes) -> None:
        (mask, fix_type, lat, lon, alt, vel_e, vel_n, vel_u, pdop, _h_unc, _v_unc) = _A111.unpack(
            data[:50]
        )
        cycle = self._cycle
        if cycle is None:
            return
        if mask & 0x02:
            return  # ECEF position: not decoded
        cycle.lat_deg, cycle.lon_deg = lat, lon
        if mask & 0x04:
            cycle.alt_msl_m = alt
        else:
            cycle.alt_hae_m = alt
        if not mask & 0x08:
            cycle.vel_enu_mps = (vel_e, vel_n, vel_u)
        cycle.mode = {1: FixMode.FIX_2D, 2: FixMode.FIX_3D}.get(fix_type, FixMode.NO_FIX)
        cycle.status = FixStatus.TIME_ONLY if mask & 0x01 else FixStatus.AUTONOMOUS
        if cycle.dops is None:
            cycle.dops = Dops(pdop=pdop)

    def _tsip1_satellite(self, data: bytes) -> None:
        _num, sv_type, prn, azimuth, elevation, snr, flags, _tow = _A200.unpack(data[:27])
        cycle = self._cycle
        if cycle is None:
            return
        has_position = bool(flags & 1)
        cycle.satellites.append(
            Satellite(
                _TSIP1_GNSS.get(sv_type, "??"),
                prn,
                elevation if has_position and abs(elevation) <= 90.0 else None,
                azimuth if has_position and 0.0 <= azimuth <= 360.0 else None,
                snr,
                bool(flags & 6),
            )
        )

    def _tsip1_status(self, data: bytes) -> None:
        _rx_mode, status, _progress, pdop, hdop, vdop, tdop, _temp_c = _A311.unpack(data[:23])
        cycle = self._cycle
        if cycle is None:
            return
        cycle.dops = Dops(hdop=hdop, vdop=vdop, pdop=pdop, tdop=tdop)
        if status in (1, 255):
            cycle.mode = FixMode.FIX_3D  # gpsd: "3D (time only)", "GPS time fix (OD mode)"
        if status in (0, 4, 5, 6):
            if cycle.status is None:
                cycle.status = FixStatus.AUTONOMOUS
        elif status in (1, 2, 3):
            cycle.status = FixStatus.UNKNOWN
        elif status == 255:
            cycle.status = FixStatus.TIME_ONLY
        if pdop > DEAD_RECKONING_PDOP:
            cycle.status = FixStatus.DEAD_RECKONING  # gpsd's reading of a PDOP over 10


# TSIP v1 satellite type -> constellation (as the NMEA talker would name it).
_TSIP1_GNSS = {
    1: "GP",
    2: "GP",
    3: "GP",
    5: "GL",
    6: "GL",
    9: "GP",
    13: "GB",
    14: "GB",
    15: "GB",
    17: "GA",
    18: "GA",
    19: "GA",
    20: "GA",
    22: "GQ",
    23: "GQ",
    24: "GQ",
    26: "GI",
}


def _unix_of(day: date) -> float:
    return float((day - date(1970, 1, 1)).days * 86_400)


def _first_week_with_leap(leap_s: int) -> int:
    """The first GPS week in which GPS-UTC was ``leap_s`` (0 for an unknown count)."""
    for start_unix_s, offset_s in LEAP_SECONDS:
        if offset_s == leap_s:
            return int((start_unix_s + offset_s - GPS_EPOCH_UNIX_S) // SECONDS_PER_WEEK)
    return 0
