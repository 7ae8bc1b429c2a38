"""The DCOL link: command packets and a pure (I/O-free) handshake policy.

Command packets (builders below) are as documented on receiverhelp.trimble.com
("Data Collector format packets", which calls the host the data collector) and
summarised in the project notes (trimble-protocols.md section 1):

* single bytes outside packets: ENQ 0x05 (link test), answered ACK 0x06; NAK 0x15
  answers a command the receiver does not support or has no option for;
* 0x06 GETSERIAL -> 0x07 RETSERIAL, 0x08 GETSTAT1 -> 0x09 RECSTAT1, 0x14
  GETTIME -> 0x15 RETTIME, 0x4A GETOPT -> 0x4B RETOPT (no data bytes);
* 0x54 GETSVDATA (subtype, PRN, flags) -> 0x55 RETSVDATA (NAK: PRN out of range
  or no data for that satellite);
* 0x56 GETRAW (data type 0 measurements / 1 position, flags bit 0 concise, bit 1
  enhanced, multi-system byte 0 for RT17) -> 0x57 RAWDATA (NAK: no "Binary
  Outputs" option).

Where public documentation stops (say so to users of a 4000):

* GETRAW is documented as *one request, one reply*; continuous RT17/GSOF output
  is configured with 0x64 APPFILE (record 07h, output settings) or the web UI on
  modern receivers. No public source gives the APPFILE record layout of
  4000-series firmware (7.x), or says whether it accepts APPFILE output records
  at all (the front panel is the likely route on a 4000; unverified). So this
  module builds no APPFILE packets: without them the daemon polls with GETRAW
  (and GETSVDATA) at the rate it wants.
* Whether 4000 firmware honours the third GETRAW byte (multi-system flag) or
  expects a 2-byte GETRAW is not documented; the 3-byte form is sent.
* The normal-mode serial default of a 4000 is not stated (monitor mode is
  9600-8N1); autobaud = run :class:`DcolHandshake` per candidate setting.
* 0x80/0x87 (4000A/S compatibility, monitor mode) are undocumented and never sent.

:class:`DcolHandshake` is the policy: probe with ENQ until ACK (retrying on a
timeout), then run a list of :class:`CommandStep`; a NAK marks a step
``"nak"`` (option missing), a silent receiver ``"timeout"`` after the retries.
The transport calls :meth:`~DcolHandshake.start`, :meth:`~DcolHandshake.on_ack`,
:meth:`~DcolHandshake.on_nak`, :meth:`~DcolHandshake.on_packet`,
:meth:`~DcolHandshake.poll` with its clock and sends the bytes they return.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from .dcol import encode_packet

ENQ = 0x05
ACK = 0x06
NAK = 0x15

GETSERIAL = 0x06
RETSERIAL = 0x07
GETSTAT1 = 0x08
RECSTAT1 = 0x09
GETTIME = 0x14
RETTIME = 0x15
GETOPT = 0x4A
RETOPT = 0x4B
GETSVDATA = 0x54
RETSVDATA = 0x55
GETRAW = 0x56
RAWDATA = 0x57

GETRAW_MEASUREMENTS = 0
GETRAW_POSITION = 1


def getserial() -> bytes:
    """0x06 GETSERIAL (receiver and antenna information; reply 0x07)."""
    return encode_packet(GETSERIAL)


def getstat1() -> bytes:
    """0x08 GETSTAT1 (receiver status; reply 0x09)."""
    return encode_packet(GETSTAT1)


def gettime() -> bytes:
    """0x14 GETTIME (current time; reply 0x15)."""
    return encode_packet(GETTIME)


def getopt() -> bytes:
    """0x4A GETOPT (installed options; reply 0x4B)."""
    return encode_packet(GETOPT)


def getsvdata(subtype: int, prn: int = 0, flags: int = 0) -> bytes:
    """0x54 GETSVDATA: subtype 1 GPS ephemeris of ``prn`` (1-32), 3 ION/UTC (PRN ignored)."""
    return encode_packet(GETSVDATA, bytes((subtype & 0xFF, prn & 0xFF, flags & 0xFF)))


def getraw(data_type: int, *, concise: bool = True, enhanced: bool = False) -> bytes:
    """0x56 GETRAW: ``data_type`` 0 measurements (record 17) or 1 position (record 11).

    The format flags must be clear for the position record (the receiver's rule).
    """
    flags = 0
    if data_type == GETRAW_MEASUREMENTS:
        flags = (0x01 if concise else 0) | (0x02 if enhanced else 0)
    return encode_packet(GETRAW, bytes((data_type & 0xFF, flags, 0)))


class LinkState(enum.Enum):
    """Where the handshake is."""

    IDLE = "idle"
    PROBING = "probing"  # ENQ sent, waiting for ACK
    COMMANDS = "commands"  # running the command steps
    READY = "ready"  # all steps answered (ok or nak)
    NO_LINK = "no_link"  # ENQ never answered


@dataclass(frozen=True, slots=True)
class CommandStep:
    """One command of the start-up sequence: ``reply_type`` None means "expect ACK"."""

    name: str
    packet: bytes
    reply_type: int | None


@dataclass(frozen=True, slots=True)
class StepResult:
    """How a step ended: ``"ok"``, ``"nak"`` (option missing) or ``"timeout"``."""

    name: str
    outcome: str


class DcolHandshake:
    """ENQ/ACK link test, then the command steps, as a pure state machine.

    ``timeout_s`` is the wait per try and ``retries`` the tries after the first.
    All methods take the caller's clock ``now_s`` (any monotonic seconds) and
    return the bytes to send (``b""`` for nothing).
    """

    def __init__(
        self, steps: list[CommandStep], *, timeout_s: float = 1.0, retries: int = 2
    ) -> None:
        self._steps = list(steps)
        self._timeout_s = timeout_s
        self._retries = retries
        self.state = LinkState.IDLE
        self.results: list[StepResult] = []
        self._index = 0
        self._tries = 0
        self.deadline_s: float | None = None

    def start(self, now_s: float) -> bytes:
        """Begin (or restart) with an ENQ."""
        self.state = LinkState.PROBING
        self.results = []
        self._index = 0
        self._tries = 1
        self.deadline_s = now_s + self._timeout_s
        return bytes((ENQ,))

    def on_ack(self, now_s: float) -> bytes:
        """A bare ACK byte arrived."""
        if self.state is LinkState.PROBING:
            self.state = LinkState.COMMANDS
            return self._send_step(now_s)
        if self.state is LinkState.COMMANDS and self._current().reply_type is None:
            return self._finish_step("ok", now_s)
        return b""

    def on_nak(self, now_s: float) -> bytes:
        """A bare NAK byte arrived: the current command is not supported."""
        if self.state is LinkState.COMMANDS:
            return self._finish_step("nak", now_s)
        return b""

    def on_packet(self, packet_type: int, now_s: float) -> bytes:
        """A good DCOL frame of ``packet_type`` arrived."""
        if self.state is LinkState.COMMANDS and self._current().reply_type == packet_type:
            return self._finish_step("ok", now_s)
        return b""

    def on_bytes(self, data: bytes, now_s: float) -> bytes:
        """Feed raw bytes while no frames are expected (the ENQ probe, ACK-only steps).

        Scans for the first ACK/NAK; do not use it while the receiver streams
        binary packets (their bytes may equal 0x06/0x15): use the framer then.
        """
        for byte in data:
            if byte == ACK:
                return self.on_ack(now_s)
            if byte == NAK:
                return self.on_nak(now_s)
        return b""

    def poll(self, now_s: float) -> bytes:
        """Check the deadline: resend, give up on a step, or declare no link."""
        if self.deadline_s is None or now_s < self.deadline_s:
            return b""
        if self.state is LinkState.PROBING:
            if self._tries > self._retries:
                self.state = LinkState.NO_LINK
                self.deadline_s = None
                return b""
            self._tries += 1
            self.deadline_s = now_s + self._timeout_s
            return bytes((ENQ,))
        if self.state is LinkState.COMMANDS:
            if self._tries > self._retries:
                return self._finish_step("timeout", now_s)
            self._tries += 1
            self.deadline_s = now_s + self._timeout_s
            return self._current().packet
        return b""

    @property
    def missing(self) -> list[str]:
        """Names of the steps the receiver refused (NAK: option not installed)."""
        return [r.name for r in self.results if r.outcome == "nak"]

    def _current(self) -> CommandStep:
        return self._steps[self._index]

    def _send_step(self, now_s: float) -> bytes:
        if self._index >= len(self._steps):
            self.state = LinkState.READY
            self.deadline_s = None
            return b""
        self._tries = 1
        self.deadline_s = now_s + self._timeout_s
        return self._current().packet

    def _finish_step(self, outcome: str, now_s: float) -> bytes:
        self.results.append(StepResult(self._current().name, outcome))
        self._index += 1
        return self._send_step(now_s)


def default_steps() -> list[CommandStep]:
    """A 4000-class start-up: identify, status, then one position and one RT17 request."""
    return [
        CommandStep("serial", getserial(), RETSERIAL),
        CommandStep("status", getstat1(), RECSTAT1),
        CommandStep("position", getraw(GETRAW_POSITION), RAWDATA),
        CommandStep("measurements", getraw(GETRAW_MEASUREMENTS), RAWDATA),
        CommandStep("ion_utc", getsvdata(3), RETSVDATA),
    ]
