"""A polled Data Collector receiver through a real pty: a scripted receiver that sends
nothing by itself answers the ENQ probe, the start-up commands and every GETRAW /
GETSVDATA as the protocol notes say (trimble-protocols.md section 1); the daemon's source
and tracking layer turn its record 11 replies into epochs."""

from __future__ import annotations

import itertools
import os
import select
import threading
import time
import tty
from dataclasses import dataclass, field

from dcol_encode import encode_ion_utc, encode_record11, rawdata_frames

from markovgps.core.gnss.types import IonUtc
from markovgps.daemon.tracking.fix import SmoothedFix
from markovgps.daemon.tracking.stream import FixStream
from markovgps.drivers.dcol import encode_packet
from markovgps.drivers.framing import Framer, Protocol
from markovgps.drivers.sources import ReconnectingSource, open_source
from markovgps.drivers.sources.dcol_poll import DcolPollingSource
from markovgps.drivers.trimble_records import PositionRecord11

POLL_S = 0.2
RUN_S = 2.0
WEEK_MS0 = 345_600_000  # Thursday 00:00 GPS time of week, ms
LAT_DEG, LON_DEG, ALT_M = 33.1567, -117.0649, 200.0
ENQ, ACK, NAK = 0x05, 0x06, 0x15
ION = IonUtc(
    alpha=(1e-8, 0.0, -6e-8, 0.0),
    beta=(90112.0, 0.0, -196608.0, 0.0),
    a0_s=0.0,
    a1_s_per_s=0.0,
    tot_s=0.0,
    delta_t_ls_s=16.0,
    delta_t_lsf_s=16.0,
    ion_time_s=0.0,
    wn_t=0,
    wn_lsf=0,
    dn=0,
)


@dataclass
class ScriptedReceiver:
    """The receiver end of the pty: silent until asked, then one reply per request."""

    fd: int
    requests: list[tuple[float, int, bytes]] = field(default_factory=list)  # (t, type, data)
    probes: int = 0
    stop: threading.Event = field(default_factory=threading.Event)
    _reply_no: int = 0

    def run(self) -> None:
        framer = Framer()  # requests may arrive split or several in one read
        while not self.stop.is_set():
            ready, _, _ = select.select([self.fd], [], [], 0.05)
            if not ready:
                continue
            try:
                data = os.read(self.fd, 4096)
            except OSError:
                return
            for frame in framer.feed(data):
                if frame.protocol is Protocol.LINK and frame.raw[0] == ENQ:
                    self.probes += 1
                    os.write(self.fd, bytes((ACK,)))
                elif frame.protocol is Protocol.DCOL:
                    packet_type, body = frame.payload[1], frame.payload[3:]
                    self.requests.append((time.monotonic(), packet_type, body))
                    os.write(self.fd, self.reply(packet_type, body))

    def reply(self, packet_type: int, data: bytes) -> bytes:
        if packet_type == 0x06:  # GETSERIAL -> RETSERIAL
            return encode_packet(0x07, b"4000SSE1" + bytes(7))
        if packet_type == 0x08:  # GETSTAT1 -> RECSTAT1
            return encode_packet(0x09, bytes(8))
        if packet_type == 0x56 and data[0] == 1:  # GETRAW position -> record 11
            self._reply_no += 1
            tow_ms = WEEK_MS0 + 1000 * self._reply_no
            rec = PositionRecord11(
                lat_deg=LAT_DEG,
                lon_deg=LON_DEG,
                alt_m=ALT_M,
                clock_offset_m=0.0,
                freq_offset_hz=0.0,
                pdop=1.8,
                lat_rate_rad_per_s=0.0,
                lon_rate_rad_per_s=0.0,
                alt_rate_mps=0.0,
                gps_tow_ms=tow_ms,
                flags=0x04,  # 3-D
                prns=((1, 3), (2, 7), (3, 11), (4, 19), (5, 28)),
            )
            return b"".join(rawdata_frames(1, encode_record11(rec), self._reply_no & 0xFF, 0))
        if packet_type == 0x56:  # measurements: no RT17 option on this receiver
            return bytes((NAK,))
        if packet_type == 0x54 and data[0] == 3:  # ION/UTC
            return encode_packet(0x55, encode_ion_utc(ION))
        return bytes((NAK,))  # no ephemeris for that PRN


def test_a_silent_dcol_receiver_is_polled_and_its_positions_become_epochs() -> None:
    master, slave = os.openpty()
    tty.setraw(slave)
    tty.setraw(master)
    receiver = ScriptedReceiver(master)
    thread = threading.Thread(target=receiver.run, daemon=True)
    thread.start()
    source = open_source(f"serial:{os.ttyname(slave)}?baud=38400&dcol_poll={POLL_S}")
    assert isinstance(source, ReconnectingSource)
    stream = FixStream(source)
    stream.open()
    fixes: list[SmoothedFix] = []
    end_s = time.monotonic() + RUN_S
    try:
        for output in stream.run(duration_s=RUN_S):
            if isinstance(output, SmoothedFix):
                fixes.append(output)
            if time.monotonic() > end_s + 1.0:
                break
    finally:
        receiver.stop.set()
        thread.join(2.0)
        os.close(master)
        os.close(slave)
    assert receiver.probes >= 1  # the link test came first
    types = [t for _, t, _ in receiver.requests]
    assert types[:2] == [0x06, 0x08]  # serial number, then status
    position_polls = [t_s for t_s, t, d in receiver.requests if t == 0x56 and d[0] == 1]
    # one position request in the start-up, then one per poll interval
    assert len(position_polls) >= int(RUN_S / POLL_S) // 2
    gaps = [b - a for a, b in itertools.pairwise(position_polls[1:])]
    assert gaps and min(gaps) >= 0.8 * POLL_S
    assert any(t == 0x54 and d[0] == 1 for _, t, d in receiver.requests)  # ephemeris sweep
    assert len(fixes) >= len(position_polls) - 2
    epoch = fixes[-1].raw
    assert epoch.has_position and epoch.protocol == "dcol"
    assert abs(epoch.lat_deg - LAT_DEG) < 1e-9 and abs(epoch.lon_deg - LON_DEG) < 1e-9  # type: ignore[operator]


def test_no_answer_to_the_probe_is_retried_without_polling() -> None:
    master, slave = os.openpty()
    tty.setraw(slave)
    inner = open_source(f"serial:{os.ttyname(slave)}?baud=9600")
    assert isinstance(inner, ReconnectingSource)
    source = DcolPollingSource(inner, POLL_S)
    source.open()
    sent = b""
    end_s = time.monotonic() + 4.0
    try:
        while time.monotonic() < end_s:
            source.read(0.1)
            ready, _, _ = select.select([master], [], [], 0)
            if ready:
                sent += os.read(master, 4096)
    finally:
        source.close()
        os.close(master)
        os.close(slave)
    assert set(sent) == {ENQ}  # only link tests: no command before an ACK
    assert source.handshake.state.value == "no_link" and source.polls == 0
