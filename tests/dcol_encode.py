"""Encoder for Trimble Data Collector (DCOL) frames: the tests' and benchmarks' vectors.

The inverse of :mod:`~markovgps.drivers.rt17`, :mod:`~markovgps.drivers.gsof`
and the paging in :mod:`~markovgps.drivers.dcol`: typed values in, complete
``STX status type length data checksum ETX`` frames out, long records cut into
pages at arbitrary byte boundaries as a receiver does (0x57: at most 15 pages
of 244 payload bytes, 1-based page numbers; 0x40: at most 256 pages, 0-based).

Field values are written as given; the caller keeps the flags consistent with
the fields (e.g. FLAGS1 bit 6 set when an L1 block is wanted). Fields that are
``None`` are written as zero. Angles of the ephemeris are divided by pi (Trimble
sends semicircles, Cuc/Cus/Cic/Cis included).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence

from markovgps.core.errors import ProtocolError
from markovgps.core.gnss.types import GpsEphemeris, IonUtc
from markovgps.drivers.dcol import encode_packet
from markovgps.drivers.epoch import Dops
from markovgps.drivers.gsof import GsofCurrentTime, GsofPositionTime, GsofSigma, GsofVelocity
from markovgps.drivers.trimble_records import PositionRecord11, SvMeasurement

RAWDATA_PAGE_BYTES = 244
GENOUT_PAGE_BYTES = 247  # LENGTH <= 0xFA with the 3-byte page header


def _f(value: float | None) -> float:
    return 0.0 if value is None else value


def encode_record17(
    receive_tow_ms: float,
    clock_offset_ms: float,
    svs: Sequence[SvMeasurement],
    *,
    concise: bool = True,
    enhanced: bool = False,
) -> bytes:
    """The record 17 payload (before paging) for these satellite blocks."""
    out = bytearray(struct.pack(">ddB", receive_tow_ms, clock_offset_ms, len(svs)))
    for sv in svs:
        l1_range = _f(sv.l1_pseudorange_m)
        l2_delta = 0.0 if sv.l2_pseudorange_m is None else sv.l2_pseudorange_m - l1_range
        if concise:
            out += struct.pack(
                ">BBBbh", sv.prn, sv.flags1, sv.flags2, sv.elevation_deg, sv.azimuth_deg
            )
            if sv.flags1 & 0x40:
                out += struct.pack(
                    ">Bddf",
                    round(_f(sv.l1_snr_db) * 4),
                    l1_range,
                    _f(sv.l1_phase_cycles),
                    _f(sv.l1_doppler_hz),
                )
            if sv.flags1 & 0x01:
                out += struct.pack(
                    ">Bdf", round(_f(sv.l2_snr_db) * 4), _f(sv.l2_phase_cycles), l2_delta
                )
            if enhanced:
                out += struct.pack(
                    ">BBB", sv.iode or 0, sv.l1_slip_count or 0, sv.l2_slip_count or 0
                )
        else:
            out += struct.pack(
                ">BBBBhh", sv.prn, sv.flags1, sv.flags2, 1, sv.elevation_deg, sv.azimuth_deg
            )
            if sv.flags1 & 0x40:
                out += struct.pack(
                    ">dddd8x",
                    _f(sv.l1_snr_db),
                    l1_range,
                    _f(sv.l1_phase_cycles),
                    _f(sv.l1_doppler_hz),
                )
            if sv.flags1 & 0x01:
                out += struct.pack(">ddd", _f(sv.l2_snr_db), _f(sv.l2_phase_cycles), l2_delta)
            if enhanced:
                out += struct.pack(
                    ">BBBxd",
                    sv.iode or 0,
                    sv.l1_slip_count or 0,
                    sv.l2_slip_count or 0,
                    _f(sv.l2_doppler_hz),
                )
    return bytes(out)


def encode_record11(rec: PositionRecord11) -> bytes:
    """The record 11 payload (before paging)."""
    out = struct.pack(
        ">dddddddddIBB",
        rec.lat_deg / 180.0,
        rec.lon_deg / 180.0,
        rec.alt_m,
        rec.clock_offset_m,
        rec.freq_offset_hz,
        rec.pdop,
        rec.lat_rate_rad_per_s,
        rec.lon_rate_rad_per_s,
        rec.alt_rate_mps,
        rec.gps_tow_ms,
        rec.flags,
        len(rec.prns),
    )
    return out + b"".join(bytes(pair) for pair in rec.prns)


def rawdata_frames(
    record_type: int,
    payload: bytes,
    reply: int,
    rif: int,
    *,
    page_bytes: int = RAWDATA_PAGE_BYTES,
    status: int = 0,
) -> list[bytes]:
    """0x57 frames carrying ``payload`` in pages 1..n of reply ``reply`` (n <= 15)."""
    chunks = [payload[i : i + page_bytes] for i in range(0, len(payload), page_bytes)] or [b""]
    if len(chunks) > 15:
        raise ProtocolError(f"record of {len(payload)} bytes needs more than 15 pages")
    total = len(chunks)
    return [
        encode_packet(
            0x57, bytes((record_type, (page << 4) | total, reply & 0xFF, rif)) + chunk, status
        )
        for page, chunk in enumerate(chunks, start=1)
    ]


def encode_gps_ephemeris(eph: GpsEphemeris) -> bytes:
    """0x55 DATA (subtype 1) for this ephemeris."""
    pi = math.pi
    return struct.pack(
        ">BBHHxBiiI19dI",
        1,
        eph.prn,
        eph.week,
        eph.iodc,
        eph.iode,
        eph.tow_s,
        eph.toc_s,
        eph.toe_s,
        eph.tgd_s,
        eph.af2_s_per_s2,
        eph.af1_s_per_s,
        eph.af0_s,
        eph.crs_m,
        eph.delta_n_rad_per_s / pi,
        eph.m0_rad / pi,
        eph.cuc_rad / pi,
        eph.eccentricity,
        eph.cus_rad / pi,
        eph.sqrt_a_sqrt_m,
        eph.cic_rad / pi,
        eph.omega0_rad / pi,
        eph.cis_rad / pi,
        eph.i0_rad / pi,
        eph.crc_m,
        eph.omega_rad / pi,
        eph.omega_dot_rad_per_s / pi,
        eph.idot_rad_per_s / pi,
        eph.flags,
    )


def encode_ion_utc(ion: IonUtc) -> bytes:
    """0x55 DATA (subtype 3) for these parameters."""
    return struct.pack(
        ">BB14dBBB6x",
        3,
        0,
        *ion.alpha,
        *ion.beta,
        ion.a0_s,
        ion.a1_s_per_s,
        ion.tot_s,
        ion.delta_t_ls_s,
        ion.delta_t_lsf_s,
        ion.ion_time_s,
        ion.wn_t,
        ion.wn_lsf,
        ion.dn,
    )


def gsof_record(kind: int, body: bytes) -> bytes:
    """One GSOF record: type, length, body."""
    return bytes((kind, len(body))) + body


def gsof_position_time(rec: GsofPositionTime) -> bytes:
    """GSOF record 1."""
    return gsof_record(
        1,
        struct.pack(
            ">IHBBBB",
            rec.gps_tow_ms,
            rec.gps_week,
            rec.satellites_used,
            rec.flags1,
            rec.flags2,
            rec.init_counter,
        ),
    )


def gsof_llh(lat_rad: float, lon_rad: float, height_m: float) -> bytes:
    """GSOF record 2."""
    return gsof_record(2, struct.pack(">ddd", lat_rad, lon_rad, height_m))


def gsof_ecef(x_m: float, y_m: float, z_m: float) -> bytes:
    """GSOF record 3."""
    return gsof_record(3, struct.pack(">ddd", x_m, y_m, z_m))


def gsof_velocity(rec: GsofVelocity) -> bytes:
    """GSOF record 8 (17 bytes when ``local_heading_rad`` is set, else 13)."""
    body = struct.pack(">Bfff", rec.flags, rec.speed_mps, rec.heading_rad, rec.vertical_mps)
    if rec.local_heading_rad is not None:
        body += struct.pack(">f", rec.local_heading_rad)
    return gsof_record(8, body)


def gsof_dop(dops: Dops) -> bytes:
    """GSOF record 9 (PDOP, HDOP, VDOP, TDOP)."""
    return gsof_record(
        9, struct.pack(">ffff", _f(dops.pdop), _f(dops.hdop), _f(dops.vdop), _f(dops.tdop))
    )


def gsof_sigma(rec: GsofSigma) -> bytes:
    """GSOF record 12."""
    return gsof_record(
        12,
        struct.pack(
            ">fffffffffH",
            rec.rms,
            rec.sigma_east_m,
            rec.sigma_north_m,
            rec.cov_east_north_m2,
            rec.sigma_up_m,
            rec.semi_major_m,
            rec.semi_minor_m,
            rec.orientation_deg,
            rec.unit_variance,
            rec.epochs,
        ),
    )


def gsof_current_time(rec: GsofCurrentTime) -> bytes:
    """GSOF record 16."""
    return gsof_record(
        16, struct.pack(">IHhB", rec.gps_tow_ms, rec.gps_week, rec.utc_offset_s, rec.flags)
    )


def genout_frames(
    stream: bytes, transmission: int, *, page_bytes: int = GENOUT_PAGE_BYTES, status: int = 0
) -> list[bytes]:
    """0x40 frames carrying the GSOF record ``stream`` in pages 0..n-1 (n <= 256)."""
    chunks = [stream[i : i + page_bytes] for i in range(0, len(stream), page_bytes)] or [b""]
    if len(chunks) > 256:
        raise ProtocolError(f"GSOF stream of {len(stream)} bytes needs more than 256 pages")
    last = len(chunks) - 1
    return [
        encode_packet(0x40, bytes((transmission & 0xFF, page, last)) + chunk, status)
        for page, chunk in enumerate(chunks)
    ]
