"""A Data Collector receiver that sends nothing by itself, polled for its measurements.

A Trimble 4000-class receiver answers Data Collector (DCOL) requests but has no documented
continuous output (:mod:`markovgps.drivers.dcol_link` says what is and is not known). The
device URI option ``dcol_poll=SECONDS`` (``serial:``, ``usb:``, ``tcp://``) wraps the
receiver's byte source in :class:`DcolPollingSource`, which drives the link itself:

1. at every open (and reopen after an unplug) the :class:`~markovgps.drivers.dcol_link.
   DcolHandshake` probes with ENQ until ACK, then runs its start-up steps (serial number,
   status, one position and one measurement request, ION/UTC); a receiver that never
   answers the probe is probed again after ``REPROBE_S``;
2. then, every ``interval_s``: GETRAW for the position record (record 11) and for the
   measurements (record 17); GETSVDATA requests walk the GPS PRNs 1-32 for their broadcast
   ephemerides, one PRN per poll, a full sweep every ``EPHEMERIS_SWEEP_S`` (a receiver NAKs
   the PRNs it has no ephemeris for), with ION/UTC at the start of each sweep.

Every byte the receiver sends is passed on unchanged, so the stream decoder sees the
replies as it would a streaming receiver's (record 11 becomes an epoch; record 17 and the
ephemerides become one where the positioning code computes it). The source frames the
replies too, only to follow the handshake (ACK, NAK and which packet types arrive).

The source has no descriptor for the event loop (``fileno()`` is None): the requests go out
on a clock, which needs the reader thread's timed reads even while the receiver is silent.
"""

from __future__ import annotations

import logging

from ..dcol_link import (
    GETRAW_MEASUREMENTS,
    GETRAW_POSITION,
    DcolHandshake,
    LinkState,
    default_steps,
    getraw,
    getsvdata,
)
from ..framing import Framer, Protocol
from .base import ByteSource, Chunk, Clock, MonotonicClock, WrappedByteSource

log = logging.getLogger(__name__)

#: After a probe that was never answered, probe again after this long, s.
REPROBE_S = 10.0
#: A full sweep of ephemeris requests over PRNs 1-32 starts this often, s.
EPHEMERIS_SWEEP_S = 600.0
GPS_PRNS = range(1, 33)
SUBTYPE_GPS_EPHEMERIS = 1
SUBTYPE_ION_UTC = 3
_ACK, _NAK = 0x06, 0x15


class DcolPollingSource(WrappedByteSource):
    """``inner`` (a serial, USB or TCP byte source of a DCOL receiver) polled every
    ``interval_s`` seconds; see the module docstring."""

    def __init__(self, inner: ByteSource, interval_s: float, *, clock: Clock | None = None) -> None:
        super().__init__(inner)
        self.interval_s = interval_s
        self._clock = clock or MonotonicClock()
        self._framer = Framer()
        self.handshake = DcolHandshake(default_steps())
        self._next_poll_s = 0.0
        self._next_probe_s: float | None = None
        self._sweep_start_s: float | None = None
        self._sweep: list[int] = []
        self.polls = 0  # GETRAW rounds sent since the last open

    def open(self) -> None:
        """Open the receiver and start the handshake (ENQ)."""
        self._inner.open()
        self._framer = Framer()
        self.handshake = DcolHandshake(default_steps())
        self._sweep_start_s = None
        self._sweep = []
        self.polls = 0
        self._next_probe_s = None
        self._send(self.handshake.start(self._clock.now_s()))

    def close(self) -> None:
        self._inner.close()

    def fileno(self) -> int | None:
        """None: the requests go out on a clock, so the reader thread reads (see above)."""
        return None

    def write(self, data: bytes) -> None:
        self._inner.write(data)

    def read(self, timeout_s: float) -> Chunk | None:
        """The receiver's next bytes (or None), sending what the link is due first."""
        self._act(self._clock.now_s())
        chunk = self._inner.read(min(timeout_s, self.interval_s))
        if chunk is not None:
            self._follow(chunk)
        return chunk

    # -- the link ----------------------------------------------------------------------
    def _send(self, data: bytes) -> None:
        if data:
            self._inner.write(data)

    def _follow(self, chunk: Chunk) -> None:
        """Feed the handshake what arrived (single ACK/NAK bytes and DCOL packet types)."""
        now_s = self._clock.now_s()
        for frame in self._framer.feed(chunk.data, chunk.rx_time_s):
            if frame.protocol is Protocol.LINK:
                if frame.raw[0] == _ACK:
                    self._send(self.handshake.on_ack(now_s))
                elif frame.raw[0] == _NAK:
                    self._send(self.handshake.on_nak(now_s))
            elif frame.protocol is Protocol.DCOL:
                self._send(self.handshake.on_packet(frame.payload[1], now_s))

    def _act(self, now_s: float) -> None:
        """Retries and time-outs of the handshake; once it is done, the polls."""
        hs = self.handshake
        if hs.state in (LinkState.PROBING, LinkState.COMMANDS):
            self._send(hs.poll(now_s))
            return
        if hs.state is LinkState.NO_LINK:
            if self._next_probe_s is None:
                log.warning(
                    "%s: no ACK to the Data Collector link test (ENQ); is the receiver in "
                    "DCOL mode at this line speed? Trying again every %.0f s",
                    self.path,
                    REPROBE_S,
                )
                self._next_probe_s = now_s + REPROBE_S
            elif now_s >= self._next_probe_s:
                self._next_probe_s = None
                self._send(hs.start(now_s))
            return
        if hs.state is LinkState.READY and now_s >= self._next_poll_s:
            if self.polls == 0 and hs.missing:
                log.warning("%s: the receiver refused %s", self.path, ", ".join(hs.missing))
            self._next_poll_s = now_s + self.interval_s
            self._poll(now_s)

    def _poll(self, now_s: float) -> None:
        self.polls += 1
        out = getraw(GETRAW_POSITION) + getraw(GETRAW_MEASUREMENTS)
        if self._sweep_start_s is None or now_s - self._sweep_start_s >= EPHEMERIS_SWEEP_S:
            self._sweep_start_s = now_s
            self._sweep = list(GPS_PRNS)
            out += getsvdata(SUBTYPE_ION_UTC)
        if self._sweep:
            out += getsvdata(SUBTYPE_GPS_EPHEMERIS, self._sweep.pop(0))
        self._send(out)
