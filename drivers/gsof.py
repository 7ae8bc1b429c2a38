"""GSOF (General Serial Output Format) records carried by DCOL 0x40 GENOUT.

A GENOUT message is paged (DATA = u8 transmission number, u8 page index, u8 max
page index, then a slice of the record stream; pages are 0-based and records
may straddle pages). After reassembly the stream is a sequence of
``u8 type, u8 length, payload``. :func:`parse_gsof` reads the records that carry
position, velocity, time and accuracy; :func:`gsof_to_epoch` turns them into an
:class:`~markovgps.drivers.epoch.Epoch`.

Records decoded (receiverhelp / help.fieldsystems.trimble.com GSOF pages):

* 1 position time: u32 GPS ms, u16 week, u8 SVs used, u8 flags 1, u8 flags 2,
  u8 init counter;
* 2 LLH: f64 lat rad, f64 lon rad, f64 height m (WGS-84 ellipsoid);
* 3 ECEF: 3 x f64 m (used for the position only when record 2 is absent);
* 8 velocity: u8 flags (bit 0 valid, bit 1 from consecutive positions, bit 2
  heading valid on newer firmware), f32 horizontal speed m/s, f32 heading rad
  (true), f32 vertical m/s, optional f32 local heading;
* 9 DOP: f32 PDOP, HDOP, VDOP, TDOP (the official order);
* 12 sigma: f32 position RMS, sigma east, sigma north, cov east-north, sigma
  up, semi-major, semi-minor (m), orientation (deg from true north), unit
  variance; u16 epochs;
* 16 current time: u32 GPS ms, u16 week, i16 GPS-UTC offset s, u8 flags (bit 0
  time valid, bit 1 offset valid).

Every other record type is skipped by its length and counted as unknown.
Flags 1 bit 2/3 (horizontal/height computed) give the fix mode; flags 2 bits
0 (differential), 1 (phase), 2 (fixed; WAAS when bit 0 is clear) the status.
"""

from __future__ import annotations

import dataclasses
import math
import struct
from dataclasses import dataclass

from markovgps.core.errors import ProtocolError

from .epoch import Discards, Dops, Epoch, FixMode, FixStatus, ReceiverSigmas
from .gpstime import gps_to_unix_s

GSOF_POSITION_TIME = 1
GSOF_LLH = 2
GSOF_ECEF = 3
GSOF_VELOCITY = 8
GSOF_DOP = 9
GSOF_SIGMA = 12
GSOF_CURRENT_TIME = 16

_POSITION_TIME = struct.Struct(">IHBBBB")
_TRIPLE = struct.Struct(">ddd")
_VELOCITY = struct.Struct(">Bfff")
_DOP = struct.Struct(">ffff")
_SIGMA = struct.Struct(">fffffffffH")
_CURRENT_TIME = struct.Struct(">IHhB")

_WGS84_A_M = 6_378_137.0
_WGS84_F = 1.0 / 298.257223563


@dataclass(frozen=True, slots=True)
class GsofPositionTime:
    """Record 1."""

    gps_tow_ms: int
    gps_week: int
    satellites_used: int
    flags1: int
    flags2: int
    init_counter: int


@dataclass(frozen=True, slots=True)
class GsofVelocity:
    """Record 8; ``local_heading_rad`` only in the 17-byte form."""

    flags: int
    speed_mps: float
    heading_rad: float
    vertical_mps: float
    local_heading_rad: float | None


@dataclass(frozen=True, slots=True)
class GsofSigma:
    """Record 12."""

    rms: float
    sigma_east_m: float
    sigma_north_m: float
    cov_east_north_m2: float
    sigma_up_m: float
    semi_major_m: float
    semi_minor_m: float
    orientation_deg: float
    unit_variance: float
    epochs: int


@dataclass(frozen=True, slots=True)
class GsofCurrentTime:
    """Record 16."""

    gps_tow_ms: int
    gps_week: int
    utc_offset_s: int
    flags: int

    @property
    def time_valid(self) -> bool:
        return bool(self.flags & 0x01)

    @property
    def offset_valid(self) -> bool:
        return bool(self.flags & 0x02)


@dataclass(frozen=True, slots=True)
class GsofMessage:
    """The records of one reassembled GENOUT message that this module reads."""

    position_time: GsofPositionTime | None = None
    llh_rad_m: tuple[float, float, float] | None = None
    ecef_m: tuple[float, float, float] | None = None
    velocity: GsofVelocity | None = None
    dops: Dops | None = None
    sigma: GsofSigma | None = None
    current_time: GsofCurrentTime | None = None
    unknown_records: int = 0
    malformed_records: int = 0


def parse_gsof(stream: bytes) -> GsofMessage:
    """Read the records of a reassembled GSOF stream; bad records are counted, not raised."""
    msg = GsofMessage()
    unknown = malformed = 0
    offset = 0
    while offset < len(stream):
        if offset + 2 > len(stream):
            malformed += 1
            break
        kind, length = stream[offset], stream[offset + 1]
        body = stream[offset + 2 : offset + 2 + length]
        offset += 2 + length
        if len(body) < length:
            malformed += 1
            break
        try:
            updated = _with_record(msg, kind, body)
        except (struct.error, ProtocolError):
            malformed += 1
            continue
        if updated is None:
            unknown += 1
        else:
            msg = updated
    return dataclasses.replace(msg, unknown_records=unknown, malformed_records=malformed)


def _with_record(msg: GsofMessage, kind: int, body: bytes) -> GsofMessage | None:
    """``msg`` with record ``kind`` added; ``None`` for a record type not read here."""
    replace = dataclasses.replace
    if kind == GSOF_POSITION_TIME:
        return replace(msg, position_time=GsofPositionTime(*_POSITION_TIME.unpack_from(body)))
    if kind == GSOF_LLH:
        return replace(msg, llh_rad_m=_TRIPLE.unpack_from(body))
    if kind == GSOF_ECEF:
        return replace(msg, ecef_m=_TRIPLE.unpack_from(body))
    if kind == GSOF_VELOCITY:
        flags, speed, heading, vertical = _VELOCITY.unpack_from(body)
        local = struct.unpack_from(">f", body, 13)[0] if len(body) >= 17 else None
        return replace(msg, velocity=GsofVelocity(flags, speed, heading, vertical, local))
    if kind == GSOF_DOP:
        pdop, hdop, vdop, tdop = _DOP.unpack_from(body)
        return replace(msg, dops=Dops(hdop=hdop, vdop=vdop, pdop=pdop, tdop=tdop))
    if kind == GSOF_SIGMA:
        return replace(msg, sigma=GsofSigma(*_SIGMA.unpack_from(body)))
    if kind == GSOF_CURRENT_TIME:
        return replace(msg, current_time=GsofCurrentTime(*_CURRENT_TIME.unpack_from(body)))
    return None


def ecef_to_llh(x_m: float, y_m: float, z_m: float) -> tuple[float, float, float]:
    """WGS-84 (lat_deg, lon_deg, height_m) of an ECEF point (iterative; < 1 mm on Earth)."""
    e2 = _WGS84_F * (2.0 - _WGS84_F)
    p_m = math.hypot(x_m, y_m)
    lat_rad = math.atan2(z_m, p_m * (1.0 - e2))
    height_m = 0.0
    for _ in range(8):
        sin_lat = math.sin(lat_rad)
        n_m = _WGS84_A_M / math.sqrt(1.0 - e2 * sin_lat * sin_lat)
        height_m = p_m / max(math.cos(lat_rad), 1e-12) - n_m
        lat_rad = math.atan2(z_m, p_m * (1.0 - e2 * n_m / (n_m + height_m)))
    return math.degrees(lat_rad), math.degrees(math.atan2(y_m, x_m)), height_m


def gsof_to_epoch(
    msg: GsofMessage, device: str, leap_s: int | None, discards: Discards | None = None
) -> Epoch | None:
    """The fix of one GSOF message, or ``None`` when it holds no position or time.

    ``leap_s`` (GPS - UTC) is the offset to use; ``None`` uses the table in
    :mod:`~markovgps.drivers.gpstime`. A message with record 16 alone yields no epoch.
    """
    pt = msg.position_time
    if pt is None and msg.llh_rad_m is None and msg.ecef_m is None:
        return None
    time_s: float | None = None
    if pt is not None:
        time_s = gps_to_unix_s(pt.gps_week, pt.gps_tow_ms / 1000.0, leap_s)
    elif msg.current_time is not None and msg.current_time.time_valid:
        ct = msg.current_time
        time_s = gps_to_unix_s(ct.gps_week, ct.gps_tow_ms / 1000.0, leap_s)
    lat_deg = lon_deg = alt_m = None
    if msg.llh_rad_m is not None:
        lat_deg, lon_deg = math.degrees(msg.llh_rad_m[0]), math.degrees(msg.llh_rad_m[1])
        alt_m = msg.llh_rad_m[2]
    elif msg.ecef_m is not None:
        lat_deg, lon_deg, alt_m = ecef_to_llh(*msg.ecef_m)
    mode, status = _fix_of(pt, has_position=lat_deg is not None)
    speed = track = climb = None
    vel = msg.velocity
    if vel is not None and vel.flags & 0x01:
        speed, climb = vel.speed_mps, vel.vertical_mps
        if vel.flags & 0x04 or vel.local_heading_rad is None:
            track = math.degrees(vel.heading_rad) % 360.0
    sigmas = None
    if msg.sigma is not None:
        sg = msg.sigma
        sigmas = ReceiverSigmas(
            rms_m=sg.rms,
            major_m=sg.semi_major_m,
            minor_m=sg.semi_minor_m,
            orient_deg=sg.orientation_deg,
            lat_m=sg.sigma_north_m,
            lon_m=sg.sigma_east_m,
            alt_m=sg.sigma_up_m,
        )
    return Epoch(
        device=device,
        time_s=time_s,
        mode=mode,
        status=status,
        lat_deg=lat_deg if mode >= FixMode.FIX_2D else None,
        lon_deg=lon_deg if mode >= FixMode.FIX_2D else None,
        alt_hae_m=alt_m if mode == FixMode.FIX_3D else None,
        speed_mps=speed,
        track_deg=track,
        climb_mps=climb,
        satellites_used=pt.satellites_used if pt is not None else None,
        dops=msg.dops,
        sigmas=sigmas,
        discards=discards if discards is not None else Discards(),
        protocol="gsof",
    )


def _fix_of(pt: GsofPositionTime | None, has_position: bool) -> tuple[FixMode, FixStatus]:
    if pt is None:
        # Position without record 1: no flags say how good it is.
        return (FixMode.FIX_3D if has_position else FixMode.UNKNOWN), FixStatus.UNKNOWN
    horizontal, height = pt.flags1 & 0x04, pt.flags1 & 0x08
    if not horizontal or not has_position:
        return FixMode.NO_FIX, FixStatus.UNKNOWN
    mode = FixMode.FIX_3D if height else FixMode.FIX_2D
    differential, phase, fixed = pt.flags2 & 0x01, pt.flags2 & 0x02, pt.flags2 & 0x04
    if differential and phase:
        status = FixStatus.RTK_FIXED if fixed else FixStatus.RTK_FLOAT
    elif differential or fixed:  # bit 2 without bit 0 = WAAS/SBAS, gpsd's DGPS
        status = FixStatus.DGPS
    else:
        status = FixStatus.AUTONOMOUS
    return mode, status
