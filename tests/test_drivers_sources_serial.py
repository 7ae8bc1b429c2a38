"""The serial source through REAL pseudo-terminals: data, splits, unplug and replug.

A pty stands in for the receiver's tty; a symlink to its slave plays the part of
/dev/serial/by-id/...: "unplug" closes the master and removes the link, "replug" creates a
new pty and points the link at it, as udev does.
"""

from __future__ import annotations

import itertools
import os
import random
import select
import threading
import time
import tty
from pathlib import Path

import pytest
from conftest import StepClock

from markovgps.core.errors import DeviceLostError
from markovgps.drivers.sources import Backoff, Chunk, ReconnectingSource
from markovgps.drivers.sources.serialport import SerialSource
from markovgps.drivers.sources.uri import LineSettings, SerialSettings

DEADLINE_S = 10.0


class Pty:
    """A pty pair with a raw slave; the test writes the receiver side (the master)."""

    def __init__(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.slave_path = os.ttyname(self.slave)

    def unplug(self) -> None:
        os.close(self.master)
        os.close(self.slave)

    def read_master(self, size: int) -> bytes:
        """Exactly ``size`` bytes the source wrote to the receiver (bounded wait)."""
        got = b""
        end_s = time.monotonic() + DEADLINE_S
        while len(got) < size and time.monotonic() < end_s:
            ready, _, _ = select.select([self.master], [], [], 0.2)
            if ready:
                got += os.read(self.master, size - len(got))
        return got


def read_bytes(source: ReconnectingSource | SerialSource, size: int) -> list[Chunk]:
    chunks: list[Chunk] = []
    end_s = time.monotonic() + DEADLINE_S
    while sum(len(c.data) for c in chunks) < size and time.monotonic() < end_s:
        chunk = source.read(0.2)
        if chunk is not None:
            chunks.append(chunk)
    return chunks


@pytest.fixture
def nmea_bytes(gpsd_testdata: Path) -> bytes:
    return (gpsd_testdata / "trimble" / "nmea-rtk.log").read_bytes()


def test_bytes_flow_through_a_pty_in_random_splits(nmea_bytes: bytes) -> None:
    pty = Pty()
    source = SerialSource(SerialSettings(pty.slave_path, LineSettings(baud=38400)))
    rng = random.Random(7)

    def feed() -> None:
        pos = 0
        while pos < len(nmea_bytes):
            step = rng.randint(1, 300)
            os.write(pty.master, nmea_bytes[pos : pos + step])
            pos += step
            if rng.random() < 0.2:
                time.sleep(0.002)

    with source:
        writer = threading.Thread(target=feed)
        writer.start()
        chunks = read_bytes(source, len(nmea_bytes))
        writer.join()
        assert b"".join(c.data for c in chunks) == nmea_bytes
        assert len(chunks) > 1
        assert all(c.rx_time_s > 1.6e9 for c in chunks)  # wall clock receive times
        assert source.fileno() is not None
        source.write(b"$PTNLQVR,S*5C\r\n")
        assert pty.read_master(15) == b"$PTNLQVR,S*5C\r\n"
    assert source.fileno() is None
    pty.unplug()


def test_exclusive_open_refuses_a_second_reader() -> None:
    pty = Pty()
    first = SerialSource(SerialSettings(pty.slave_path))
    second = SerialSource(SerialSettings(pty.slave_path))
    with first, pytest.raises(DeviceLostError, match="cannot open"):
        second.open()
    pty.unplug()


def test_unplug_and_replug_at_the_same_path(tmp_path: Path) -> None:
    link = tmp_path / "usb-Trimble_USB_Serial_Cable-if00-port0"
    setup = [b"$PTNLSNM,0005,01*52\r\n", b"\x10\x35\x12\x02\x00\x08\x10\x03"]
    setup_len = sum(len(b) for b in setup)
    states: list[tuple[bool, str]] = []
    first = Pty()
    link.symlink_to(first.slave_path)
    source = ReconnectingSource(
        SerialSource(SerialSettings(str(link))),
        setup=setup,
        backoff=Backoff(initial_s=0.05, factor=2.0, max_s=0.2),
        on_state=lambda active, path: states.append((active, path)),
    )
    source.open()
    assert states == [(True, str(link))]
    assert first.read_master(setup_len) == b"".join(setup)
    os.write(first.master, b"$GPGGA,first*00\r\n")
    assert b"".join(c.data for c in read_bytes(source, 17)) == b"$GPGGA,first*00\r\n"

    first.unplug()
    link.unlink()
    for _ in range(5):  # the reader notices, then keeps failing to reopen, without raising
        assert source.read(0.1) is None
    assert states[-1] == (False, str(link))
    assert not source.connected and source.fileno() is None

    second = Pty()
    link.symlink_to(second.slave_path)
    end_s = time.monotonic() + DEADLINE_S
    while not source.connected and time.monotonic() < end_s:
        source.read(0.1)
    assert states == [(True, str(link)), (False, str(link)), (True, str(link))]
    assert source.reconnects == 1
    assert second.read_master(setup_len) == b"".join(setup)  # set-up re-sent on the new port
    os.write(second.master, b"$GPGGA,second*00\r\n")
    assert b"".join(c.data for c in read_bytes(source, 18)) == b"$GPGGA,second*00\r\n"
    source.close()
    assert states[-1][0] is False
    second.unplug()


class CountingSerial(SerialSource):
    def __init__(self, settings: SerialSettings) -> None:
        super().__init__(settings)
        self.opens_at: list[float] = []
        self.clock: StepClock | None = None

    def open(self) -> None:
        assert self.clock is not None
        self.opens_at.append(self.clock.now)
        super().open()


def test_backoff_is_exponential_capped_and_never_busy(tmp_path: Path) -> None:
    inner = CountingSerial(SerialSettings(str(tmp_path / "no-such-tty")))
    clock = StepClock()
    inner.clock = clock
    source = ReconnectingSource(
        inner, backoff=Backoff(initial_s=0.5, factor=2.0, max_s=4.0), clock=clock
    )
    source.open()  # first attempt at once; fails quietly
    for _ in range(200):
        assert source.read(1.0) is None
    gaps = [b - a for a, b in itertools.pairwise(inner.opens_at)]
    assert gaps[:5] == pytest.approx([0.5, 1.0, 2.0, 4.0, 4.0])
    assert all(g == pytest.approx(4.0) for g in gaps[3:])
    assert all(0.0 < w <= 1.0 for w in clock.waits)  # waits in slices of the read timeout
    # 200 reads of up to 1 s cover about 200 s: one attempt per 4 s at most, never a spin.
    assert len(inner.opens_at) <= 1 + clock.now / 4.0 + 3
