"""One byte-stream demultiplexer for NMEA-0183, Trimble TSIP (v0 and v1) and Trimble DCOL.

A receiver port may carry several protocols at once (a Trimble receiver can send NMEA,
TSIP or Data Collector packets on one line), and the same numeric packet ID means
different things in TSIP and DCOL. So the *framer* decides the protocol from the framing,
never a decoder from an ID. :class:`Framer` is incremental: ``feed(chunk)`` returns the
frames completed by that chunk; chunks may be split anywhere.

Recognised frames (``Frame.protocol``):

``"nmea"``
    ``$`` or ``!`` + printable text + ``*hh`` + CR LF (LF only, extra CRs and blanks before
    the line end are tolerated, as gpsd does). The checksum (XOR of the bytes between the
    start character and ``*``, hex digits in either case) is required; a line without one
    is discarded, and so is a line longer than :data:`NMEA_MAX_BYTES`. ``payload`` is the
    text between the start character and ``*``. ``!`` (AIS) lines are framed like ``$``
    lines; decoders may ignore them.
``"tsip"``
    ``DLE id data DLE ETX`` with every DLE in ``id data`` doubled; the packet ends at an ETX
    preceded by an odd number of DLEs. There is no checksum, so a packet is accepted only
    when its ID and unstuffed length match :data:`TSIP_LENGTHS` (gpsd's whitelist).
    ``payload`` is ``id + data``, unstuffed.
``"tsip1"``
    TSIP v1 (RES 720 and later): ``DLE id subid len_hi len_lo mode data csum DLE ETX``,
    stuffed the same way; ``len`` counts ``mode data csum``; the XOR of ``id .. csum`` is 0.
    ``payload`` is ``id .. csum``, unstuffed.
``"dcol"``
    Trimble Data Collector: ``STX status type length data checksum ETX``; checksum =
    (status + type + length + sum(data)) mod 256; no stuffing. ``payload`` is
    ``status type length data`` (the checksum and ETX stripped).
``"link"``
    A single ACK (0x06), NAK (0x15) or ENQ (0x05) byte right after a frame (or at the
    start of the stream): a DCOL link reply. The same values inside garbage are garbage.
``"comment"``
    A ``#`` line that starts at a line boundary (gpsd's comment packet; recorded logs use
    ``# Date: yyyy-mm-dd``). ``payload`` is the text after ``#`` without the line end.

Every byte that ends up in no frame is counted in :attr:`FramerStats.bytes_discarded`,
and every well-framed NMEA line, TSIP v1 or DCOL packet whose checksum fails in
:attr:`FramerStats.bad_checksums`. After a failed candidate the scan resumes at the byte
after its start character (so a packet hidden behind a false start is still found),
except that a TSIP candidate that overran :data:`TSIP_MAX_BYTES` does not let another
TSIP start inside the overrun region be tried again (this keeps the scan linear).

Memory is bounded: input is taken in pieces of :data:`FEED_PIECE_BYTES`, and a candidate
frame that is still incomplete is abandoned when it exceeds its protocol's maximum, so the
internal buffer never exceeds :data:`MAX_BUFFER_BYTES` (``Framer.buffered_bytes``).
"""

from __future__ import annotations

import enum
import re
from dataclasses import dataclass, field

DLE = 0x10
ETX = 0x03
STX = 0x02
ENQ = 0x05
ACK = 0x06
NAK = 0x15
LF = 0x0A

NMEA_MAX_BYTES = 256  # longest NMEA line accepted, start character to LF inclusive
COMMENT_MAX_BYTES = 512
TSIP_MAX_BYTES = 1024  # longest TSIP packet accepted, as received (stuffed)
DCOL_MAX_BYTES = 255 + 6
FEED_PIECE_BYTES = 2048
MAX_BUFFER_BYTES = 4096

# Unstuffed data length (after the ID) of TSIP v0 packets, as in gpsd's packet lexer.
# A value is either an exact length or a (min, max) range.
TSIP_LENGTHS: dict[int, int | tuple[int, int]] = {
    0x13: (0, 250),
    0x1C: (7, 250),
    0x41: 10,
    0x42: 16,
    0x43: 20,
    0x45: 10,
    0x46: 2,
    0x47: (1, 250),
    0x48: 22,
    0x49: 32,
    0x4A: 20,
    0x4B: 3,
    0x4C: 17,
    0x54: 12,
    0x55: 4,
    0x56: 20,
    0x57: 8,
    0x5A: 25,
    0x5B: 16,
    0x5C: 24,
    0x5D: 26,
    0x5E: 2,
    0x5F: 66,
    0x6C: (18, 242),
    0x6D: (17, 49),
    0x82: 1,
    0x83: 36,
    0x84: 36,
    0x8F: (1, 250),
    0xBB: 40,
    0xBC: (1, 250),
}
# gpsd's lexer accepts 0x1C from a total length of 11 (7 data bytes), 0x47 when the total
# length is a multiple of 5 (checked below), and 0xBB with 40 or 43 data bytes.
TSIP1_IDS = range(0x90, 0xA6)  # TSIP v1 packet IDs (RES 720 family)
TSIP1_MAX_PAYLOAD = 512

_START = re.compile(rb"[$!#\x10\x02\x05\x06\x15]")
# A complete NMEA line: start, printable body without $ ! *, checksum, CR LF or LF.
_NMEA_LINE = re.compile(rb"[$!]([\x20\x22\x23\x25-\x29\x2b-\x7e]*)\*([0-9A-Fa-f]{2})[ \t]*\r*\n")
_NMEA_TEXT = re.compile(rb"[$!][\x20-\x7e]*\r*\n")
_COMMENT_LINE = re.compile(rb"#([\t\x20-\x7e]*?)\r*\n")
_DLE_RUN = re.compile(rb"\x10+")
_OTHER_START = re.compile(rb"[$!]")
_PRINTABLE_TAIL = re.compile(rb"[\t\r\x20-\x7e]*")

_BAD_CHECKSUM = "bad-checksum"
_NEED_MORE = -1  # candidate incomplete: wait for more bytes
_REJECT = -2  # candidate is not a frame: discard its start byte and rescan


class Protocol(enum.StrEnum):
    """What a frame is (``Frame.protocol``; see the module docstring for each)."""

    NMEA = "nmea"
    TSIP = "tsip"
    TSIP1 = "tsip1"
    DCOL = "dcol"
    LINK = "link"
    COMMENT = "comment"


@dataclass(frozen=True, slots=True)
class Frame:
    """One recognised frame.

    ``raw`` is the bytes exactly as received (NMEA is passed on byte for byte);
    ``payload`` is the unstuffed content described in the module docstring;
    ``rx_time_s`` is the receive time (POSIX s) of the chunk that held the last byte;
    ``bytes_discarded`` and ``bad_checksums`` are the framer's counters when the frame was
    recognised (so they do not depend on how the stream was chunked).
    """

    protocol: Protocol
    raw: bytes
    payload: bytes
    rx_time_s: float | None = None
    bytes_discarded: int = 0
    bad_checksums: int = 0


@dataclass(slots=True)
class FramerStats:
    """Cumulative counters of one :class:`Framer`."""

    bytes_in: int = 0
    bytes_discarded: int = 0  # bytes that belong to no frame
    bad_checksums: int = 0  # well-framed NMEA lines, TSIP v1 / DCOL packets, wrong checksum
    frames: dict[str, int] = field(default_factory=dict)  # frames emitted, per protocol


class Framer:
    """Incremental demultiplexer: ``feed(chunk)`` -> completed :class:`Frame` values."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self._base = 0  # stream offset of _buf[0]
        self._no_tsip_before = 0  # stream offset before which no TSIP start is tried again
        self._prev_byte = LF  # the byte just before _buf[0] (for comment detection)
        self._at_boundary = True  # the scan position follows a frame (or the stream start)
        self.stats = FramerStats()

    @property
    def buffered_bytes(self) -> int:
        """Bytes held back while waiting for the rest of a frame (at most MAX_BUFFER_BYTES)."""
        return len(self._buf)

    def feed(self, chunk: bytes, rx_time_s: float | None = None) -> list[Frame]:
        """Frames completed by ``chunk`` (in stream order)."""
        frames: list[Frame] = []
        self.stats.bytes_in += len(chunk)
        if len(chunk) <= FEED_PIECE_BYTES:
            self._buf += chunk
            self._scan(frames, rx_time_s, final=False)
        else:
            for start in range(0, len(chunk), FEED_PIECE_BYTES):
                self._buf += chunk[start : start + FEED_PIECE_BYTES]
                self._scan(frames, rx_time_s, final=False)
        return frames

    def flush(self, rx_time_s: float | None = None) -> list[Frame]:
        """End of stream: give up on any incomplete frame (its bytes count as discarded)."""
        frames: list[Frame] = []
        self._scan(frames, rx_time_s, final=True)
        self._discard(len(self._buf))
        self._consume(len(self._buf))
        return frames

    # -- scanning -------------------------------------------------------------------------

    def _discard(self, count: int) -> None:
        self.stats.bytes_discarded += count

    def _consume(self, count: int) -> None:
        if count:
            self._prev_byte = self._buf[count - 1]
            del self._buf[:count]
            self._base += count

    def _emit(
        self,
        frames: list[Frame],
        protocol: Protocol,
        raw: bytes,
        payload: bytes,
        rx_time_s: float | None,
    ) -> None:
        stats = self.stats
        frames.append(
            Frame(protocol, raw, payload, rx_time_s, stats.bytes_discarded, stats.bad_checksums)
        )
        stats.frames[protocol] = stats.frames.get(protocol, 0) + 1

    def _scan(self, frames: list[Frame], rx_time_s: float | None, *, final: bool) -> None:
        buf = self._buf
        n = len(buf)
        pos = 0
        boundary = self._at_boundary  # True right after a frame: link bytes are accepted
        while pos < n:
            match = _START.search(buf, pos)
            if match is None:
                self._discard(n - pos)
                pos = n
                boundary = False
                break
            start = match.start()
            if start > pos:
                self._discard(start - pos)
                boundary = False
            emitted = len(frames)
            c = buf[start]
            if c in {0x24, 0x21}:  # $ !
                end = self._nmea(frames, start, rx_time_s)
            elif c == DLE:
                end = self._tsip(frames, start, rx_time_s)
            elif c == STX:
                end = self._dcol(frames, start, rx_time_s)
            elif c == 0x23:  # '#'
                end = self._comment(frames, start, rx_time_s)
            elif boundary:  # ACK / NAK / ENQ between frames
                self._emit(frames, Protocol.LINK, bytes(buf[start : start + 1]), b"", rx_time_s)
                end = start + 1
            else:  # the same byte values inside garbage are garbage
                end = _REJECT
            if end == _NEED_MORE:
                if final:
                    end = _REJECT
                else:
                    pos = start
                    break
            if end == _REJECT:
                self._discard(1)
                pos = start + 1
                boundary = False
            else:
                pos = end
                boundary = len(frames) > emitted
        self._at_boundary = boundary
        self._consume(pos)

    def _nmea(self, frames: list[Frame], start: int, rx_time_s: float | None) -> int:
        buf = self._buf
        line = _NMEA_LINE.match(buf, start, start + NMEA_MAX_BYTES)
        if line is not None:
            end = line.end()
            body = line.group(1)
            checksum = 0
            for byte in body:
                checksum ^= byte
            if checksum != int(line.group(2), 16):
                self.stats.bad_checksums += 1
                self._discard(end - start)
                return end
            self._emit(frames, Protocol.NMEA, bytes(buf[start:end]), body, rx_time_s)
            return end
        newline = buf.find(b"\n", start, start + NMEA_MAX_BYTES)
        if newline < 0:
            if len(buf) - start < NMEA_MAX_BYTES:
                # A start character inside the rest may begin the real sentence: only wait
                # when the candidate is still plausible text.
                other = _OTHER_START.search(buf, start + 1)
                if other is None and _plausible_text(buf, start + 1):
                    return _NEED_MORE
            return _REJECT
        other = _OTHER_START.search(buf, start + 1, newline)
        if other is not None:
            # Truncated sentence followed by another start: drop the fragment.
            self._discard(other.start() - start)
            return other.start()
        if _NMEA_TEXT.match(buf, start, newline + 1) is not None:
            # Printable line without a valid checksum field: not a sentence.
            self._discard(newline + 1 - start)
            return newline + 1
        return _REJECT

    def _comment(self, frames: list[Frame], start: int, rx_time_s: float | None) -> int:
        buf = self._buf
        previous = buf[start - 1] if start > 0 else self._prev_byte
        if previous != LF:
            return _REJECT
        line = _COMMENT_LINE.match(buf, start, start + COMMENT_MAX_BYTES)
        if line is not None:
            end = line.end()
            self._emit(frames, Protocol.COMMENT, bytes(buf[start:end]), line.group(1), rx_time_s)
            return end
        if len(buf) - start < COMMENT_MAX_BYTES and _plausible_text(buf, start + 1):
            return _NEED_MORE
        return _REJECT

    def _tsip(self, frames: list[Frame], start: int, rx_time_s: float | None) -> int:
        buf = self._buf
        n = len(buf)
        if self._base + start < self._no_tsip_before:
            return _REJECT
        if n - start < 2:
            return _NEED_MORE
        packet_id = buf[start + 1]
        if packet_id == DLE:
            # A run of DLEs: only the last one can start a packet.
            run = _DLE_RUN.match(buf, start)
            assert run is not None
            last = run.end() - 1
            self._discard(last - start)
            return last
        max_payload = _tsip_max_payload(packet_id)
        if max_payload == 0:
            return _REJECT  # ETX or an ID no TSIP receiver sends
        limit = min(n, start + TSIP_MAX_BYTES)
        i = start + 2
        pairs = 0  # stuffed DLE pairs seen
        while True:
            k = buf.find(DLE, i, limit)
            if k < 0 or k + 1 >= limit:
                scanned = limit if k < 0 else k
                if scanned - start - 1 - pairs > max_payload or limit - start >= TSIP_MAX_BYTES:
                    # Longer than any packet with this ID: not a packet start, and no TSIP
                    # start inside the scanned bytes is tried again (keeps the scan linear).
                    self._no_tsip_before = self._base + scanned
                    return _REJECT
                return _NEED_MORE
            following = buf[k + 1]
            if following == DLE:
                pairs += 1
                i = k + 2
                continue
            if following == ETX:
                end = k + 2
                break
            # DLE followed by neither DLE nor ETX: no packet ends here; the DLE may start one.
            self._discard(k - start)
            return k
        payload = bytes(buf[start + 1 : end - 2]).replace(b"\x10\x10", b"\x10")
        protocol = _tsip_protocol(payload)
        if protocol is None:
            return _REJECT
        if not isinstance(protocol, Protocol):  # _BAD_CHECKSUM
            self.stats.bad_checksums += 1
            return _REJECT
        self._emit(frames, protocol, bytes(buf[start:end]), payload, rx_time_s)
        return end

    def _dcol(self, frames: list[Frame], start: int, rx_time_s: float | None) -> int:
        buf = self._buf
        n = len(buf)
        if n - start < 4:
            return _NEED_MORE
        length = buf[start + 3]
        end = start + length + 6
        if n < end:
            return _NEED_MORE
        if buf[end - 1] != ETX:
            return _REJECT
        checksum = (sum(buf[start + 1 : end - 2])) & 0xFF
        if checksum != buf[end - 2]:
            self.stats.bad_checksums += 1
            return _REJECT
        raw = bytes(buf[start:end])
        self._emit(frames, Protocol.DCOL, raw, raw[1:-2], rx_time_s)
        return end


def _plausible_text(buf: bytearray, start: int) -> bool:
    """True when ``buf[start:]`` holds only printable ASCII, TAB and CR (an unfinished line)."""
    return _PRINTABLE_TAIL.fullmatch(buf, start) is not None


def _tsip_max_payload(packet_id: int) -> int:
    """Longest unstuffed payload (ID included) a packet with this ID can have; 0: none."""
    if packet_id in TSIP1_IDS:
        return TSIP1_MAX_PAYLOAD
    expected = TSIP_LENGTHS.get(packet_id)
    if expected is None:
        return 0
    longest = expected if isinstance(expected, int) else expected[1]
    return 1 + max(longest, 43 if packet_id == 0xBB else 0)


def _tsip_protocol(payload: bytes) -> Protocol | str | None:
    """``"tsip1"``, ``"tsip"``, :data:`_BAD_CHECKSUM` (a TSIP v1 packet whose checksum
    fails) or ``None`` (not a TSIP packet) for an unstuffed payload."""
    packet_id = payload[0]
    if packet_id in TSIP1_IDS and len(payload) >= 6:
        declared = (payload[2] << 8) | payload[3]
        if declared != len(payload) - 4:
            return None
        checksum = 0
        for byte in payload:
            checksum ^= byte
        return Protocol.TSIP1 if checksum == 0 else _BAD_CHECKSUM
    expected = TSIP_LENGTHS.get(packet_id)
    if expected is None:
        return None
    data_len = len(payload) - 1
    if isinstance(expected, int):
        ok = data_len == expected or (packet_id == 0xBB and data_len == 43)
    else:
        ok = expected[0] <= data_len <= expected[1]
        if packet_id == 0x47:
            ok = ok and (data_len - 1) % 5 == 0
    return Protocol.TSIP if ok else None
