"""Typed values decoded from Trimble Data Collector (DCOL) packets, other than fixes.

Fixes (0x57 record 11, 0x40 GSOF) become :class:`~markovgps.drivers.epoch.Epoch`;
everything else a 4000-class receiver streams for post-processing is one of the
frozen values below:

* :class:`RawMeasurementEpoch` / :class:`SvMeasurement`: 0x57 record type 0
  ("record 17", real-time survey data), one value per receiver epoch.
* :class:`PositionRecord11`: 0x57 record type 1, kept as its own value so that
  the encoder and the decoder share one description (the decoder turns it into
  an Epoch).
* 0x55 subtypes 1 and 3 (GPS ephemeris, ION/UTC) are decoded into core's
  :class:`~markovgps.core.gnss.types.GpsEphemeris` and
  :class:`~markovgps.core.gnss.types.IonUtc`: positioning needs them whatever the
  receiver format. Trimble sends angles (Cuc/Cus/Cic/Cis too, unlike IS-GPS-200) in
  semicircles; the decoder converts them to radians.

Units are in the field names. Carrier phase is kept with the sign Trimble sends
(RTKLIB ``rt17.c`` negates it to get the RINEX convention; so does
:meth:`SvMeasurement.l1_phase_rinex_cycles`).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class SvMeasurement:
    """One satellite's block of a record 17 (concise or expanded format).

    ``None`` marks a value the block did not carry or flagged invalid. SNR is the
    receiver's signal-strength measure in dB (the concise byte is dB x 4, the
    expanded double is dB). ``l2_pseudorange_m`` is the full L2 range (the record
    carries L2 - L1; it is added back here). ``l2_squared`` is True when the L2
    phase comes from codeless squaring (FLAGS1 bit 5 clear; no L2 range then).
    """

    prn: int
    flags1: int
    flags2: int
    elevation_deg: int
    azimuth_deg: int
    l1_snr_db: float | None = None
    l1_pseudorange_m: float | None = None
    l1_phase_cycles: float | None = None
    l1_doppler_hz: float | None = None
    l2_snr_db: float | None = None
    l2_phase_cycles: float | None = None
    l2_pseudorange_m: float | None = None
    l2_doppler_hz: float | None = None  # expanded + enhanced format only
    l2_squared: bool = False
    iode: int | None = None  # enhanced format only
    l1_slip_count: int | None = None  # enhanced: cycle-slip roll-over counter
    l2_slip_count: int | None = None

    @property
    def l1_cycle_slip(self) -> bool:
        """FLAGS1 bit 1: L1 cycle slip since the previous record 17."""
        return bool(self.flags1 & 0x02)

    @property
    def l2_cycle_slip(self) -> bool:
        """FLAGS1 bit 2: L2 cycle slip since the previous record 17."""
        return bool(self.flags1 & 0x04)

    @property
    def l1_p_code(self) -> bool:
        """FLAGS2 bit 0: L1 tracked with P code (else C/A)."""
        return bool(self.flags2 & 0x01)

    @property
    def l2_p_code(self) -> bool:
        """FLAGS2 bit 1: L2 tracked with P code."""
        return bool(self.flags2 & 0x02)

    @property
    def l2_encrypted(self) -> bool:
        """FLAGS2 bit 2: L2 tracking of the encrypted (Y) code."""
        return bool(self.flags2 & 0x04)

    @property
    def l1_phase_rinex_cycles(self) -> float | None:
        """L1 phase with the RINEX sign (phase grows with range), as RTKLIB writes it."""
        return None if self.l1_phase_cycles is None else -self.l1_phase_cycles

    @property
    def l2_phase_rinex_cycles(self) -> float | None:
        """L2 phase with the RINEX sign; ``None`` for squared L2 (no RINEX equivalent)."""
        if self.l2_phase_cycles is None or self.l2_squared:
            return None
        return -self.l2_phase_cycles


@dataclass(frozen=True, slots=True)
class RawMeasurementEpoch:
    """One record 17: all satellites measured at one receive time.

    ``receive_tow_s`` is the receive time in seconds of the GPS week (the record
    gives milliseconds as a double); RT17 carries no week, so ``gps_week`` comes
    from the decoder's week source (GSOF 1/16, a configured week, or the host
    clock; ``None`` when none is known) and ``time_s`` (POSIX UTC) is ``None``
    then. ``clock_offset_s`` is the receiver clock offset (``None``: the record's
    0.0, "not known").
    """

    device: str
    receive_tow_s: float
    gps_week: int | None
    time_s: float | None
    clock_offset_s: float | None
    concise: bool
    enhanced: bool
    measurements: tuple[SvMeasurement, ...]


@dataclass(frozen=True, slots=True)
class PositionRecord11:
    """0x57 record type 1 ("record 11"), the receiver's position solution.

    ``flags`` bits 0-2 are the position type (0 clock only, 1 height only, 2/3 2D,
    4 3D, 5 3D wide-area/network RTK), bit 3 RTK fixed (else float), bit 4 DGPS
    corrections used. ``prns`` lists (channel, PRN) of the satellites used.
    """

    lat_deg: float
    lon_deg: float
    alt_m: float
    clock_offset_m: float
    freq_offset_hz: float
    pdop: float
    lat_rate_rad_per_s: float
    lon_rate_rad_per_s: float
    alt_rate_mps: float
    gps_tow_ms: int
    flags: int
    prns: tuple[tuple[int, int], ...]


@dataclass(frozen=True, slots=True)
class DcolCounters:
    """Cumulative counts of what a :class:`~markovgps.drivers.dcol.DcolDecoder` skipped.

    Pages are 0x57/0x40 fragments: ``bad_pages`` had an impossible page header,
    ``duplicate_pages`` repeated a page already held, ``out_of_order_pages``
    arrived before a lower-numbered page of their message (they are kept and
    reassembled), ``incomplete_messages`` were dropped with pages missing.
    ``unknown_types`` are packet types the decoder does not handle,
    ``unknown_records`` known packets whose record type/subtype it does not
    handle, ``malformed`` payloads too short or inconsistent to decode.
    """

    packets: int = 0
    bad_pages: int = 0
    duplicate_pages: int = 0
    out_of_order_pages: int = 0
    incomplete_messages: int = 0
    unknown_types: int = 0
    unknown_records: int = 0
    malformed: int = 0
    skipped_gsof_records: int = 0  # GSOF record types not read (SV info, ...): not errors

    @property
    def unparsed(self) -> int:
        """Everything counted here that did not become a value."""
        return (
            self.bad_pages
            + self.duplicate_pages
            + self.incomplete_messages
            + self.unknown_types
            + self.unknown_records
            + self.malformed
        )
