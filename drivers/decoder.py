"""The receiver-bytes-to-reports entry point: framer + protocol decoders + epoch assembly.

:class:`StreamDecoder` is what every transport (serial, USB, TCP, replay) feeds: bytes in,
reports out. One instance per device; it is incremental and never raises on bad input.

* NMEA sentences -> :mod:`.nmea` -> :class:`.assembler.NmeaAssembler` -> :class:`.epoch.Epoch`
  and :class:`.sky.Sky`
* TSIP v0/v1 packets -> :class:`.tsip.TsipDecoder` -> Epoch and Sky
* Trimble Data Collector packets -> :class:`.dcol.DcolDecoder` -> Epoch and DCOL/GSOF
  records (raw measurements, ephemerides); measurement epochs -> :mod:`.positioning` ->
  a computed Epoch and Sky after the record (``spp``: ``"auto"``, the default, while the
  stream has sent no position record of its own; ``"on"`` always; ``"off"`` never)
* ``# Date: yyyy-mm-dd`` comment lines set the date hint (century of two-digit years,
  GPS week rollover), as gpsd does for its regression logs; other comments are ignored.
* DCOL link bytes (ACK/NAK/ENQ) between packets -> :class:`LinkEvent` (for the DCOL
  handshake), counted in :attr:`DecoderCounters.link_events`.
* An RTKLIB solution stream (a ``.pos`` file, rtkrcv's output: it starts with a ``%``
  header line) -> :class:`.rtklib_pos.PosDecoder` -> Epoch. It is told apart by its first
  bytes and then read as a whole by that decoder (its lines are not receiver frames);
  unreadable lines count as ``unparsed``.

Reports are returned in stream order. ``flush()`` emits what is still pending (end of
stream, or a receiver that went quiet). ``on_frame``, when set, is called with every frame
(raw bytes as received) before it is decoded, e.g. to pass NMEA through to clients.
"""

from __future__ import annotations

import logging
import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import date

from markovgps.core.errors import ProtocolError

from .assembler import NmeaAssembler, cycle_key
from .dcol import DcolDecoder, DcolReport
from .epoch import Discards, Epoch
from .framing import Frame, Framer, Protocol
from .gpsd_log import parse_date_comment
from .nmea import NmeaRangeError, parse_sentence, sentence_address
from .positioning import Positioner
from .rtklib_pos import PosDecoder, looks_like_pos
from .sky import Sky
from .tsip import TsipDecoder

log = logging.getLogger(__name__)

MAX_CACHED_KEYS = 256


SPP_MODES = ("auto", "on", "off")
LINK_NAMES = {0x05: "ENQ", 0x06: "ACK", 0x15: "NAK"}


@dataclass(frozen=True, slots=True)
class LinkEvent:
    """A DCOL single-byte link reply seen between packets: ``"ACK"``, ``"NAK"`` or ``"ENQ"``."""

    device: str
    kind: str
    rx_time_s: float | None


#: What the decoder returns: fixes, satellite views, DCOL link replies, and the Data
#: Collector's other records (raw measurements, ephemerides).
Report = Epoch | Sky | LinkEvent | DcolReport


@dataclass(slots=True)
class DecoderCounters:
    """What the decoder saw and threw away (cumulative)."""

    bytes_in: int = 0
    bytes_discarded: int = 0
    bad_checksums: int = 0
    unparsed: int = 0  # well-framed sentences/packets whose content could not be decoded
    out_of_range: int = 0  # of those, NMEA sentences with an impossible value (lat > 90, ...)
    late_sentences: int = 0  # sentences/packets for an epoch already emitted
    link_events: int = 0
    frames: dict[str, int] = field(default_factory=dict)


class StreamDecoder:
    """Bytes of one receiver in, :class:`.epoch.Epoch` / :class:`.sky.Sky` / records out."""

    def __init__(
        self,
        device: str,
        date_hint: date | None = None,
        *,
        spp: str = "auto",
        gps_week: int | None = None,
    ) -> None:
        """``gps_week``: the configured GPS week of RT17 records, the last resort after the
        stream's own weeks and the date hint (:mod:`.positioning`, :mod:`.dcol`)."""
        if spp not in SPP_MODES:
            raise ValueError(f"spp must be one of {', '.join(SPP_MODES)}, got {spp!r}")
        self.device = device
        self.spp = spp
        self.positioner = Positioner(
            device, protocol="rt17-spp", date_hint=date_hint, gps_week=gps_week
        )
        self._dcol_has_positions = False
        self.date_hint = date_hint
        self.framer = Framer()
        self.nmea = NmeaAssembler(device, date_hint)
        self.tsip = TsipDecoder(device, date_hint)
        self.dcol = DcolDecoder(device, gps_week=gps_week)
        self._unparsed = 0
        self._out_of_range = 0
        self._link_events = 0
        self._discards_seen = (-1, -1, -1)
        self._keys: dict[bytes, str] = {}  # sentence address -> cycle key
        self._pos: PosDecoder | None = None  # set when the stream is an RTKLIB solution
        self._pos_bytes = 0
        self._started = False  # the first non-blank bytes have been seen
        # Called with every frame before it is decoded (e.g. to pass NMEA through raw).
        self.on_frame: Callable[[Frame], None] | None = None

    @property
    def counters(self) -> DecoderCounters:
        """A snapshot of the counters."""
        stats = self.framer.stats
        pos_bad = 0 if self._pos is None else self._pos.bad_lines
        return DecoderCounters(
            bytes_in=stats.bytes_in + self._pos_bytes,
            bytes_discarded=stats.bytes_discarded,
            bad_checksums=stats.bad_checksums,
            unparsed=self._unparsed + self.tsip.unparsed + pos_bad,
            out_of_range=self._out_of_range,
            late_sentences=self.nmea.late_records + self.tsip.late_packets,
            link_events=self._link_events,
            frames=dict(stats.frames),
        )

    def set_date_hint(self, hint: date) -> None:
        """The day the session was recorded (a log's ``# Date:``): century and week rollover."""
        self.date_hint = hint
        self.positioner.date_hint = hint
        self.nmea.set_date_hint(hint)
        self.tsip.set_date_hint(hint)

    def feed(self, chunk: bytes, rx_time_s: float | None = None) -> list[Report]:
        """Reports completed by ``chunk`` (received at ``rx_time_s``, POSIX seconds)."""
        if not self._started:
            if not chunk.strip():
                return []
            self._started = True
            if looks_like_pos(chunk):
                self._pos = PosDecoder(self.device)
        if self._pos is not None:
            self._pos_bytes += len(chunk)
            return list(self._pos.feed(chunk))
        frames = self.framer.feed(chunk, rx_time_s)
        if not frames:
            return []
        return self._decode(frames)

    def flush(self, *, end_of_stream: bool = True) -> list[Report]:
        """Emit the pending epochs.

        At the end of the stream (the default) the framer gives up on an incomplete frame
        first; for a timeout (``end_of_stream=False``, the line went quiet) the framer keeps
        its bytes, in case the rest of the frame still arrives.
        """
        if self._pos is not None:
            return list(self._pos.flush()) if end_of_stream else []
        reports = self._decode(self.framer.flush()) if end_of_stream else []
        reports.extend(self.nmea.flush())
        reports.extend(self.tsip.flush())
        return reports

    def _cycle_key(self, payload: bytes) -> str:
        """The cycle-learning key of a sentence (cached per address)."""
        comma = payload.find(b",")
        address = payload[:comma] if comma >= 0 else payload
        key = self._keys.get(address)
        if key is None:
            key = cycle_key(sentence_address(payload))
            if address != b"PTNL" and len(self._keys) < MAX_CACHED_KEYS:
                self._keys[address] = key
        return key

    def _update_discards(self, frame: Frame) -> None:
        """Give the assemblers the counters as of ``frame`` (for Epoch.discards)."""
        seen = (frame.bytes_discarded, frame.bad_checksums, self._unparsed + self.tsip.unparsed)
        if seen != self._discards_seen:
            self._discards_seen = seen
            discards = Discards(*seen)
            self.nmea.discards = discards
            self.tsip.discards = discards

    def _decode(self, frames: list[Frame]) -> list[Report]:
        reports: list[Report] = []
        on_frame = self.on_frame
        for frame in frames:
            if on_frame is not None:
                on_frame(frame)
            self._update_discards(frame)
            protocol = frame.protocol
            if protocol is Protocol.NMEA:
                payload = frame.payload
                try:
                    record = parse_sentence(payload)
                except ProtocolError as exc:
                    self._unparsed += 1
                    self._out_of_range += isinstance(exc, NmeaRangeError)
                    log.debug("%s: NMEA sentence skipped: %s", self.device, exc)
                    continue
                reports.extend(self.nmea.add(record, self._cycle_key(payload)))
            elif protocol is Protocol.TSIP or protocol is Protocol.TSIP1:
                reports.extend(self.tsip.add(frame))
            elif protocol is Protocol.DCOL:
                payload = frame.payload
                try:
                    decoded = self.dcol.feed(payload[0], payload[1], payload[3:], frame.rx_time_s)
                    reports.extend(decoded if self.spp == "off" else self._positions(decoded))
                except (ProtocolError, ValueError, IndexError, struct.error) as exc:
                    self._unparsed += 1
                    log.warning("%s: DCOL packet 0x%02X skipped: %s", self.device, payload[1], exc)
            elif protocol is Protocol.COMMENT:
                hint = parse_date_comment(frame.payload)
                if hint is not None:
                    self.set_date_hint(hint)
            elif protocol is Protocol.LINK:
                self._link_events += 1
                kind = LINK_NAMES[frame.raw[0]]
                reports.append(LinkEvent(self.device, kind, frame.rx_time_s))
        return reports

    def _positions(self, decoded: list[DcolReport]) -> list[Report]:
        """``decoded`` with a computed Epoch and Sky after each solved measurement epoch."""
        out: list[Report] = []
        for report in decoded:
            out.append(report)
            if isinstance(report, Epoch) and report.has_position:
                self._dcol_has_positions = True
                continue
            fix = self.positioner.feed(report)
            if fix is not None and (self.spp == "on" or not self._dcol_has_positions):
                out.extend((fix.epoch, fix.sky))
        return out
