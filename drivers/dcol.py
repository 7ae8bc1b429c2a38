"""Packet-level decoder for the Trimble Data Collector (DCOL) format.

The byte framer (``framing.py``) finds ``STX status type length data checksum
ETX`` frames and calls :meth:`DcolDecoder.feed` once per good frame. The decoder
reassembles paged 0x57 RAWDATA and 0x40 GENOUT messages (see
:mod:`~markovgps.drivers.dcol_pages`), decodes the payloads
(:mod:`~markovgps.drivers.rt17`, :mod:`~markovgps.drivers.gsof`) and returns:

* :class:`~markovgps.drivers.epoch.Epoch` for 0x57 record 11 and for GSOF
  messages with a position;
* :class:`~markovgps.drivers.trimble_records.RawMeasurementEpoch` for record 17;
* :class:`~markovgps.drivers.trimble_records.GpsEphemeris` and
  :class:`~markovgps.drivers.trimble_records.IonUtc` for 0x55 subtypes 1 and 3.

It never raises on bad input: everything skipped is counted in
:attr:`DcolDecoder.counters`, and ``Epoch.discards.unparsed`` carries that
count (the framer owns ``bytes_discarded`` and ``bad_checksums``).

GPS week. RT17 (record 17 and record 11) carries only a time of week. The
week of each record is the one that puts it nearest to a reference GPS time,
in this order: the receiver's own week (the latest GSOF record 1 or 16) or the
previous record's time resolved from it or from an ephemeris (so a week
rollover inside a session is followed); else the t_oe of the latest GPS
ephemeris (0x55); else, as a fallback until one of those arrives, the previous
record's fallback time, the ``gps_week`` given to the constructor (the
configuration's ``[device] gps_week``), or the host receive time ``rx_time_s``
(POSIX seconds, the "system week"; one before the GPS epoch, such as a replay's
clock from 0, gives none). With none of these the record keeps
``gps_week=None`` and ``time_s=None``. This is the positioner's order
(:mod:`.positioning`: ephemerides, then a date hint, then the configured week).
(RTKLIB's ``-WEEK=n`` instead overrides the receiver; here the receiver and its
ephemerides win and the configured week is a fallback.)
GPS-UTC comes from GSOF 16 (when flagged valid), else ION/UTC ``delta_t_ls``,
else the table in :mod:`~markovgps.drivers.gpstime`.

:func:`split_frames` is a minimal frame splitter for tests and tools; the
daemon uses ``framing.py``. :func:`encode_packet` frames one packet (the commands
of :mod:`~markovgps.drivers.dcol_link`, whose ENQ/ACK handshake policy is there);
the test vectors' record encoders are in the tests (``tests/dcol_encode.py``).

Record 11 mapping: position type 0/1 (clock only, height only) -> NO_FIX,
2/3 -> 2D, 4/5 -> 3D; type 5 (wide-area/network RTK) -> RTK fixed/float by
bit 3; else bit 4 (DGPS corrections) -> DGPS; else autonomous. Its altitude is
taken as height above the WGS-84 ellipsoid (receiverhelp says only
"altitude"), and the latitude/longitude/altitude rates become ``vel_enu_mps``.
Packet types other than 0x40/0x55/0x57 (replies such as 0x07 RETSERIAL) are
counted as unknown types.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import struct

from markovgps.core.errors import ProtocolError
from markovgps.core.gnss.types import GpsEphemeris, IonUtc

from . import rt17
from .dcol_pages import PageAssembler
from .epoch import Discards, Dops, Epoch, FixMode, FixStatus
from .gpstime import GPS_EPOCH_UNIX_S, SECONDS_PER_WEEK, gps_to_unix_s, leap_seconds_at_gps
from .gsof import GsofMessage, gsof_to_epoch, parse_gsof
from .trimble_records import (
    DcolCounters,
    PositionRecord11,
    RawMeasurementEpoch,
)

logger = logging.getLogger(__name__)

#: What :meth:`DcolDecoder.feed` returns: fixes (record 11, GSOF), raw measurement epochs
#: (record 17), ephemerides and ION/UTC parameters (0x55).
DcolReport = Epoch | RawMeasurementEpoch | GpsEphemeris | IonUtc

STX = 0x02
ETX = 0x03
GENOUT = 0x40
RETSVDATA = 0x55
RAWDATA = 0x57

_GENOUT_KIND = 0x1_0000  # page-key kind for GENOUT; RAWDATA uses (record type << 8) | flags
_PAGE_COUNTS = ("duplicate_pages", "out_of_order_pages", "incomplete_messages")
_WGS84_A_M = 6_378_137.0
_WGS84_E2 = 6.694_379_990_14e-3


class DcolDecoder:
    """Turns DCOL packets from one receiver into epochs and typed records."""

    def __init__(self, device: str, *, gps_week: int | None = None) -> None:
        self.device = device
        self._configured_week = gps_week
        self._pages = PageAssembler()
        self._counts: dict[str, int] = {
            f.name: 0 for f in dataclasses.fields(DcolCounters) if f.name not in _PAGE_COUNTS
        }
        # GPS seconds (since the GPS epoch) of the latest GSOF 1/16 or resolved record
        self._ref_s: float | None = None
        self._ephemeris_ref_s: float | None = None
        # GPS seconds of the latest record resolved from the configured week or host clock
        self._fallback_ref_s: float | None = None
        self._leap_s: int | None = None  # from GSOF 16
        self._ion_leap_s: int | None = None  # from ION/UTC

    @property
    def counters(self) -> DcolCounters:
        """What was decoded and skipped so far (a snapshot)."""
        pages = self._pages
        return DcolCounters(
            **self._counts,
            duplicate_pages=pages.duplicate_pages,
            out_of_order_pages=pages.out_of_order_pages,
            incomplete_messages=pages.incomplete_messages,
        )

    def feed(
        self, status: int, packet_type: int, data: bytes, rx_time_s: float | None
    ) -> list[DcolReport]:
        """Decode one good frame; the epochs/records it completes (often none)."""
        del status  # receiver status bits (low battery, roving) are not used
        self._bump("packets")
        try:
            if packet_type == RAWDATA:
                return self._rawdata(data, rx_time_s)
            if packet_type == GENOUT:
                return self._genout(data, rx_time_s)
            if packet_type == RETSVDATA:
                return self._retsvdata(data)
        except (ProtocolError, ValueError, OverflowError, struct.error) as exc:
            # ValueError/OverflowError: non-finite numbers where times are built
            logger.debug("%s: DCOL 0x%02X skipped: %s", self.device, packet_type, exc)
            self._bump("malformed")
            return []
        self._bump("unknown_types")
        return []

    # -- 0x57 ---------------------------------------------------------------

    def _rawdata(self, data: bytes, rx_time_s: float | None) -> list[DcolReport]:
        if len(data) < 4:
            self._bump("bad_pages")
            return []
        record_type, page_byte, reply, rif = data[0], data[1], data[2], data[3]
        page, total = page_byte >> 4, page_byte & 0x0F
        if not 1 <= page <= total:
            self._bump("bad_pages")
            return []
        key = ((record_type << 8) | rif, reply)
        payload = self._pages.add(key, page - 1, total, bytes(data[4:]), rx_time_s)
        if payload is None:
            return []
        if record_type == rt17.RECORD_MEASUREMENTS:
            return [self._record17(payload, rif, rx_time_s)]
        if record_type == rt17.RECORD_POSITION:
            return [self._record11(rt17.decode_record11(payload), rx_time_s)]
        self._bump("unknown_records")
        return []

    def _record17(self, payload: bytes, rif: int, rx_time_s: float | None) -> RawMeasurementEpoch:
        receive_ms, clock_ms, blocks = rt17.decode_record17(payload, rif)
        tow_s = receive_ms / 1000.0
        week = self._resolve_week(tow_s, rx_time_s)
        return RawMeasurementEpoch(
            device=self.device,
            receive_tow_s=tow_s,
            gps_week=week,
            time_s=None if week is None else gps_to_unix_s(week, tow_s, self._leap()),
            clock_offset_s=clock_ms / 1000.0 if clock_ms != 0.0 else None,
            concise=bool(rif & rt17.RIF_CONCISE),
            enhanced=bool(rif & rt17.RIF_ENHANCED),
            measurements=blocks,
        )

    def _record11(self, rec: PositionRecord11, rx_time_s: float | None) -> Epoch:
        tow_s = rec.gps_tow_ms / 1000.0
        week = self._resolve_week(tow_s, rx_time_s)
        kind = rec.flags & 0x07
        mode = {0: FixMode.NO_FIX, 1: FixMode.NO_FIX, 2: FixMode.FIX_2D, 3: FixMode.FIX_2D}.get(
            kind, FixMode.FIX_3D if kind in (4, 5) else FixMode.UNKNOWN
        )
        if mode < FixMode.FIX_2D:
            status = FixStatus.UNKNOWN
        elif kind == 5:  # wide-area/network RTK: bit 3 tells fixed from float
            status = FixStatus.RTK_FIXED if rec.flags & 0x08 else FixStatus.RTK_FLOAT
        elif rec.flags & 0x10:
            status = FixStatus.DGPS
        else:
            status = FixStatus.AUTONOMOUS
        has_fix = mode >= FixMode.FIX_2D
        return Epoch(
            device=self.device,
            time_s=None if week is None else gps_to_unix_s(week, tow_s, self._leap()),
            mode=mode,
            status=status,
            lat_deg=rec.lat_deg if has_fix else None,
            lon_deg=rec.lon_deg if has_fix else None,
            alt_hae_m=rec.alt_m if mode == FixMode.FIX_3D else None,
            vel_enu_mps=_rates_to_enu(rec) if has_fix else None,
            satellites_used=len(rec.prns),
            dops=Dops(pdop=rec.pdop),
            discards=self._discards(),
            protocol="dcol",
        )

    # -- 0x40 ---------------------------------------------------------------

    def _genout(self, data: bytes, rx_time_s: float | None) -> list[DcolReport]:
        if len(data) < 3:
            self._bump("bad_pages")
            return []
        transmission, page, max_page = data[0], data[1], data[2]
        if page > max_page:
            self._bump("bad_pages")
            return []
        stream = self._pages.add(
            (_GENOUT_KIND, transmission), page, max_page + 1, bytes(data[3:]), rx_time_s
        )
        if stream is None:
            return []
        msg = parse_gsof(stream)
        self._bump("skipped_gsof_records", msg.unknown_records)
        self._bump("malformed", msg.malformed_records)
        self._learn_time(msg)
        epoch = gsof_to_epoch(msg, self.device, self._leap(), self._discards())
        return [] if epoch is None else [epoch]

    def _learn_time(self, msg: GsofMessage) -> None:
        ct = msg.current_time
        if ct is not None and ct.time_valid:
            self._ref_s = ct.gps_week * SECONDS_PER_WEEK + ct.gps_tow_ms / 1000.0
            if ct.offset_valid:
                self._leap_s = ct.utc_offset_s
        pt = msg.position_time
        if pt is not None and pt.gps_week > 0:
            self._ref_s = pt.gps_week * SECONDS_PER_WEEK + pt.gps_tow_ms / 1000.0

    # -- 0x55 ---------------------------------------------------------------

    def _retsvdata(self, data: bytes) -> list[DcolReport]:
        if not data:
            raise ProtocolError("empty RETSVDATA")
        subtype = data[0]
        if subtype == rt17.SUBTYPE_GPS_EPHEMERIS:
            eph: GpsEphemeris = rt17.decode_gps_ephemeris(data)
            self._ephemeris_ref_s = eph.week * SECONDS_PER_WEEK + eph.toe_s
            return [eph]
        if subtype == rt17.SUBTYPE_ION_UTC:
            ion: IonUtc = rt17.decode_ion_utc(data)
            if math.isfinite(ion.delta_t_ls_s) and 0 <= ion.delta_t_ls_s < 100:
                self._ion_leap_s = round(ion.delta_t_ls_s)
            return [ion]
        self._bump("unknown_records")
        return []

    # -- time ---------------------------------------------------------------

    def _resolve_week(self, tow_s: float, rx_time_s: float | None) -> int | None:
        """The record's GPS week from the first reference that exists (module doc)."""
        ref_s = self._ref_s if self._ref_s is not None else self._ephemeris_ref_s
        trusted = ref_s is not None
        if ref_s is None:
            ref_s = self._fallback_ref_s
        if ref_s is None and self._configured_week is not None:
            ref_s = self._configured_week * SECONDS_PER_WEEK + tow_s
        if ref_s is None and rx_time_s is not None and math.isfinite(rx_time_s):
            gps_s = rx_time_s - GPS_EPOCH_UNIX_S
            ref_s = gps_s + leap_seconds_at_gps(gps_s)
        if ref_s is None:
            return None
        week = round((ref_s - tow_s) / SECONDS_PER_WEEK)
        if week < 0:
            return None
        if trusted:
            self._ref_s = week * SECONDS_PER_WEEK + tow_s
        else:
            self._fallback_ref_s = week * SECONDS_PER_WEEK + tow_s
        return week

    def _leap(self) -> int | None:
        return self._leap_s if self._leap_s is not None else self._ion_leap_s

    # -- counters -----------------------------------------------------------

    def _bump(self, name: str, by: int = 1) -> None:
        self._counts[name] += by

    def _discards(self) -> Discards:
        return Discards(unparsed=self.counters.unparsed)


def _rates_to_enu(rec: PositionRecord11) -> tuple[float, float, float]:
    """(east, north, up) m/s from record 11's latitude/longitude/altitude rates."""
    lat_rad = math.radians(rec.lat_deg)
    sin2 = math.sin(lat_rad) ** 2
    prime_vertical_m = _WGS84_A_M / math.sqrt(1.0 - _WGS84_E2 * sin2)
    meridian_m = prime_vertical_m * (1.0 - _WGS84_E2) / (1.0 - _WGS84_E2 * sin2)
    north = rec.lat_rate_rad_per_s * (meridian_m + rec.alt_m)
    east = rec.lon_rate_rad_per_s * (prime_vertical_m + rec.alt_m) * math.cos(lat_rad)
    return east, north, rec.alt_rate_mps


def encode_packet(packet_type: int, data: bytes = b"", status: int = 0) -> bytes:
    """One DCOL frame, ``STX status type length data checksum ETX``; ``data`` is at most
    255 bytes (the commands the link sends a receiver, :mod:`.dcol_link`)."""
    if len(data) > 255:
        raise ProtocolError(f"DCOL data of {len(data)} bytes exceeds 255")
    checksum = (status + packet_type + len(data) + sum(data)) & 0xFF
    return bytes((STX, status, packet_type, len(data))) + data + bytes((checksum, ETX))


def split_frames(buf: bytes) -> tuple[list[tuple[int, int, bytes]], int]:
    """Good ``(status, type, data)`` frames in ``buf`` and the count of bytes skipped.

    A checker for tests and tools: scan for STX, require ETX and a good checksum,
    re-scan from STX + 1 on failure. Bare ACK/NAK bytes count as skipped.
    """
    frames: list[tuple[int, int, bytes]] = []
    skipped = 0
    i = 0
    n = len(buf)
    while i < n:
        if buf[i] != STX or i + 4 > n:
            skipped += 1
            i += 1
            continue
        length = buf[i + 3]
        end = i + 4 + length
        if end + 1 < n and buf[end + 1] == ETX and sum(buf[i + 1 : end]) & 0xFF == buf[end]:
            frames.append((buf[i + 1], buf[i + 2], bytes(buf[i + 4 : end])))
            i = end + 2
        else:
            skipped += 1
            i += 1
    return frames, skipped
