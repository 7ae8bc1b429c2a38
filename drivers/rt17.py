"""Payload decoders for 0x57 RAWDATA records and 0x55 RETSVDATA reports ("RT17").

Each function takes the bytes of one reassembled record (0x57: the payload after
the 4-byte page header, joined over pages; 0x55: the packet DATA from the
subtype byte on) and returns a typed value, or raises
:class:`~markovgps.core.errors.ProtocolError` when the bytes cannot be one.

Layouts, with offsets inside the record (all big-endian, IEEE floats):

* record 17 (0x57 record type 0), after receiverhelp "Real-time survey data
  (record type 17)" and RTKLIB ``src/rcv/rt17.c`` ``decode_type_17``: f64
  receive time (ms of GPS week), f64 clock offset (ms, 0 = unknown), u8 SV count,
  then per SV

  - concise (record interpretation flags bit 0): u8 PRN, u8 FLAGS1, u8 FLAGS2,
    i8 elevation deg, i16 azimuth deg; if FLAGS1 bit 6 (L1 data): u8 SNR (dB x 4),
    f64 pseudorange m, f64 phase cycles (valid if FLAGS1 bit 4), f32 Doppler Hz;
    if FLAGS1 bit 0 (L2 loaded): u8 SNR (dB x 4), f64 phase cycles, f32 L2 - L1
    range m (valid if FLAGS1 bit 5, else the phase is squared L2 and there is no
    range); if enhanced (flags bit 1): u8 IODE, u8 L1 and u8 L2 slip counters.
  - expanded: u8 PRN, u8 FLAGS1, u8 FLAGS2, u8 FLAG STATUS (bit 0 must be set,
    else FLAGS1/2 are undefined and the record is rejected, as RTKLIB does),
    i16 elevation, i16 azimuth; L1: f64 SNR dB, f64 range, f64 phase, f64
    Doppler, 8 reserved bytes; L2: f64 SNR dB, f64 phase, f64 L2 - L1 range;
    enhanced: u8 IODE, u8, u8 slip counters, 1 reserved, f64 L2 Doppler Hz.

  The L1 block is read only when FLAGS1 bit 6 is set (receiverhelp's "bytes
  always present" note is not what RTKLIB, tested on a 4000SSi, does).
* record 11 (0x57 record type 1), receiverhelp "Position (record type 11)":
  f64 lat, f64 lon (semicircles), f64 altitude m, f64 clock offset m, f64
  frequency offset Hz, f64 PDOP, f64 lat rate, f64 lon rate (rad/s), f64 alt
  rate m/s, u32 GPS ms of week, u8 flags, u8 SV count, count x (u8 channel, u8 PRN).
* 0x55 subtype 1 GPS ephemeris (receiverhelp "GPS ephemeris report"): u8
  subtype, u8 PRN, u16 week, u16 IODC, reserved, u8 IODE, i32 TOW, i32 TOC,
  u32 TOE, f64 x 19 (TGD af2 af1 af0 Crs dn M0 Cuc e Cus sqrtA Cic Omega0 Cis i0
  Crc omega Omegadot IDOT), u32 flags.
* 0x55 subtype 3 ION/UTC (RTKLIB ``decode_ion_utc_data``): u8 subtype, 1 byte,
  f64 alpha0-3, beta0-3, A0, A1, tot, dtLS, dtLSF, ion time, u8 WNt, u8 WNlsf,
  u8 DN, 6 reserved.

Not decoded (counted as unknown records by the decoder): 0x57 record types 2
(event mark), 6 (RT27, layout not public) and 7 (record 29); 0x55 subtypes other
than 1 and 3 (almanacs, SV flags, GLONASS/Galileo/QZSS/BeiDou ephemerides).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from markovgps.core.errors import ProtocolError
from markovgps.core.gnss.types import GpsEphemeris, IonUtc

from .trimble_records import PositionRecord11, SvMeasurement

RIF_CONCISE = 0x01
RIF_ENHANCED = 0x02

RECORD_MEASUREMENTS = 0  # record 17
RECORD_POSITION = 1  # record 11

SUBTYPE_GPS_EPHEMERIS = 1
SUBTYPE_ION_UTC = 3

_HEADER17 = struct.Struct(">ddB")
_C_SV = struct.Struct(">BBBbh")
_C_L1 = struct.Struct(">Bddf")
_C_L2 = struct.Struct(">Bdf")
_C_ENH = struct.Struct(">BBB")
_X_SV = struct.Struct(">BBBBhh")
_X_L1 = struct.Struct(">dddd8x")
_X_L2 = struct.Struct(">ddd")
_X_ENH = struct.Struct(">BBBxd")
_REC11 = struct.Struct(">dddddddddIBB")
_EPH = struct.Struct(">BBHHxBiiI19dI")
_IONUTC = struct.Struct(">BB14dBBB6x")

EPHEMERIS_DATA_LENGTH = _EPH.size  # 176
ION_UTC_DATA_LENGTH = _IONUTC.size  # 123


def decode_record17(payload: bytes, rif: int) -> tuple[float, float, tuple[SvMeasurement, ...]]:
    """(receive time ms of week, clock offset ms, SV blocks) of one record 17."""
    try:
        receive_ms, clock_ms, count = _HEADER17.unpack_from(payload, 0)
        offset = _HEADER17.size
        blocks: list[SvMeasurement] = []
        enhanced = bool(rif & RIF_ENHANCED)
        for _ in range(count):
            layout = _CONCISE if rif & RIF_CONCISE else _EXPANDED
            sv, offset = _sv_block(payload, offset, enhanced, layout)
            blocks.append(sv)
    except struct.error as exc:
        raise ProtocolError(f"record 17 truncated: {exc}") from exc
    if not math.isfinite(receive_ms) or not 0.0 <= receive_ms < 604_800_000.0:
        raise ProtocolError(f"record 17 receive time {receive_ms!r} ms is not a time of week")
    return receive_ms, clock_ms, tuple(blocks)


@dataclass(frozen=True, slots=True)
class _BlockLayout:
    """Record 17's per-SV block in one of its two encodings (concise or expanded)."""

    sv: struct.Struct
    l1: struct.Struct
    l2: struct.Struct
    enh: struct.Struct
    snr_scale: float  # concise SNR is a byte in dB * 4; expanded, a double in dB
    expanded: bool


_CONCISE = _BlockLayout(_C_SV, _C_L1, _C_L2, _C_ENH, 0.25, expanded=False)
_EXPANDED = _BlockLayout(_X_SV, _X_L1, _X_L2, _X_ENH, 1.0, expanded=True)


def _sv_block(
    payload: bytes, offset: int, enhanced: bool, layout: _BlockLayout
) -> tuple[SvMeasurement, int]:
    fields = layout.sv.unpack_from(payload, offset)
    offset += layout.sv.size
    if layout.expanded:
        prn, flags1, flags2, flag_status, elev, azim = fields
        if not flag_status & 0x01:
            raise ProtocolError(f"record 17 expanded block PRN {prn}: FLAG STATUS bit 0 clear")
    else:
        prn, flags1, flags2, elev, azim = fields
    l1_snr = l1_range = l1_phase = l1_doppler = None
    l2_snr = l2_phase = l2_range = l2_doppler = None
    if flags1 & 0x40:
        snr, l1_range, phase, l1_doppler = layout.l1.unpack_from(payload, offset)
        offset += layout.l1.size
        l1_snr = snr * layout.snr_scale
        l1_phase = phase if flags1 & 0x10 else None
    if flags1 & 0x01:
        snr, l2_phase, delta = layout.l2.unpack_from(payload, offset)
        offset += layout.l2.size
        l2_snr = snr * layout.snr_scale
        if flags1 & 0x20 and l1_range is not None:
            l2_range = l1_range + delta
    iode = slip1 = slip2 = None
    if enhanced:
        extra = layout.enh.unpack_from(payload, offset)
        offset += layout.enh.size
        iode, slip1, slip2 = extra[:3]
        if layout.expanded:
            l2_doppler = extra[3]
    sv = SvMeasurement(
        prn=prn,
        flags1=flags1,
        flags2=flags2,
        elevation_deg=elev,
        azimuth_deg=azim,
        l1_snr_db=l1_snr,
        l1_pseudorange_m=l1_range,
        l1_phase_cycles=l1_phase,
        l1_doppler_hz=l1_doppler,
        l2_snr_db=l2_snr,
        l2_phase_cycles=l2_phase,
        l2_pseudorange_m=l2_range,
        l2_doppler_hz=l2_doppler,
        l2_squared=bool(flags1 & 0x01) and not flags1 & 0x20,
        iode=iode,
        l1_slip_count=slip1,
        l2_slip_count=slip2,
    )
    return sv, offset


def decode_record11(payload: bytes) -> PositionRecord11:
    """The position record (0x57 record type 1)."""
    try:
        fields = _REC11.unpack_from(payload, 0)
        count = fields[11]
        prns = tuple(
            (payload[_REC11.size + 2 * i], payload[_REC11.size + 2 * i + 1]) for i in range(count)
        )
    except (struct.error, IndexError) as exc:
        raise ProtocolError(f"record 11 truncated: {exc}") from exc
    return PositionRecord11(
        lat_deg=fields[0] * 180.0,
        lon_deg=fields[1] * 180.0,
        alt_m=fields[2],
        clock_offset_m=fields[3],
        freq_offset_hz=fields[4],
        pdop=fields[5],
        lat_rate_rad_per_s=fields[6],
        lon_rate_rad_per_s=fields[7],
        alt_rate_mps=fields[8],
        gps_tow_ms=fields[9],
        flags=fields[10],
        prns=prns,
    )


def decode_gps_ephemeris(data: bytes) -> GpsEphemeris:
    """0x55 subtype 1 (``data`` starts at the subtype byte)."""
    try:
        f = _EPH.unpack_from(data, 0)
    except struct.error as exc:
        raise ProtocolError(f"GPS ephemeris truncated: {exc}") from exc
    _subtype, prn, week, iodc, iode, tow, toc, toe = f[:8]
    (tgd, af2, af1, af0, crs, dn, m0, cuc, ecc, cus, sqrt_a, cic, omg0, cis, i0, crc, omg,
     omgd, idot) = f[8:27]  # fmt: skip
    flags = f[27]
    if not 1 <= prn <= 32:
        raise ProtocolError(f"GPS ephemeris PRN {prn} out of range")
    pi = math.pi
    return GpsEphemeris(
        prn=prn,
        week=week,
        iodc=iodc,
        iode=iode,
        tow_s=tow,
        toc_s=toc,
        toe_s=toe,
        tgd_s=tgd,
        af2_s_per_s2=af2,
        af1_s_per_s=af1,
        af0_s=af0,
        crs_m=crs,
        delta_n_rad_per_s=dn * pi,
        m0_rad=m0 * pi,
        cuc_rad=cuc * pi,
        eccentricity=ecc,
        cus_rad=cus * pi,
        sqrt_a_sqrt_m=sqrt_a,
        cic_rad=cic * pi,
        omega0_rad=omg0 * pi,
        cis_rad=cis * pi,
        i0_rad=i0 * pi,
        crc_m=crc,
        omega_rad=omg * pi,
        omega_dot_rad_per_s=omgd * pi,
        idot_rad_per_s=idot * pi,
        flags=flags,
    )


def decode_ion_utc(data: bytes) -> IonUtc:
    """0x55 subtype 3 (``data`` starts at the subtype byte)."""
    try:
        f = _IONUTC.unpack_from(data, 0)
    except struct.error as exc:
        raise ProtocolError(f"ION/UTC truncated: {exc}") from exc
    doubles = f[2:16]
    return IonUtc(
        alpha=(doubles[0], doubles[1], doubles[2], doubles[3]),
        beta=(doubles[4], doubles[5], doubles[6], doubles[7]),
        a0_s=doubles[8],
        a1_s_per_s=doubles[9],
        tot_s=doubles[10],
        delta_t_ls_s=doubles[11],
        delta_t_lsf_s=doubles[12],
        ion_time_s=doubles[13],
        wn_t=f[16],
        wn_lsf=f[17],
        dn=f[18],
    )
