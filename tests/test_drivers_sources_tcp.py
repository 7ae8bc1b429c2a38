"""The TCP source against a loopback server that drops the connection between sessions."""

from __future__ import annotations

import itertools
import socket
import threading
import time
from pathlib import Path

import pytest
from conftest import StepClock

from markovgps.drivers.sources import Backoff, open_source
from markovgps.drivers.sources.reconnect import ReconnectingSource
from markovgps.drivers.sources.tcp import TcpSource
from markovgps.drivers.sources.uri import TcpSettings

DEADLINE_S = 10.0


class Server:
    """Serves one payload per accepted connection, then closes it; records what it was sent."""

    def __init__(self, payloads: list[bytes], expect_bytes: int) -> None:
        self._listener = socket.create_server(("127.0.0.1", 0))
        self._listener.settimeout(DEADLINE_S)
        self.port = self._listener.getsockname()[1]
        self._payloads = payloads
        self._expect_bytes = expect_bytes
        self.received: list[bytes] = []
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        with self._listener:
            for payload in self._payloads:
                conn, _ = self._listener.accept()
                with conn:
                    conn.settimeout(DEADLINE_S)
                    got = b""
                    while len(got) < self._expect_bytes:  # the client's set-up comes first
                        part = conn.recv(4096)
                        if not part:
                            break
                        got += part
                    self.received.append(got)
                    conn.sendall(payload)


def test_tcp_source_reconnects_and_resends_setup(gpsd_testdata: Path) -> None:
    body = (gpsd_testdata / "nmea" / "tcp-test.log").read_bytes()
    halves = [body[: len(body) // 2], body[len(body) // 2 :]]
    setup = b"?WATCH;\r\n"
    server = Server(halves, len(setup))
    states: list[bool] = []
    source = open_source(
        f"tcp://127.0.0.1:{server.port}",
        setup=[setup],
        on_state=lambda active, _path: states.append(active),
        backoff=Backoff(initial_s=0.05, max_s=0.2),
    )
    assert isinstance(source, ReconnectingSource)
    assert source.path == f"tcp://127.0.0.1:{server.port}"
    got = b""
    end_s = time.monotonic() + DEADLINE_S
    with source:
        while len(got) < len(body) and time.monotonic() < end_s:
            chunk = source.read(0.2)
            if chunk is not None:
                got += chunk.data
    server.thread.join(DEADLINE_S)
    assert got == body
    assert server.received == [setup, setup]
    assert states[:3] == [True, False, True]
    assert source.reconnects == 1


def test_connection_refused_is_retried_quietly() -> None:
    with socket.create_server(("127.0.0.1", 0)) as probe:
        port = probe.getsockname()[1]
    # Nothing listens on the port now: every attempt is refused, read returns None.
    source = open_source(f"tcp://127.0.0.1:{port}", backoff=Backoff(initial_s=0.05, max_s=0.1))
    with source:
        assert all(source.read(0.05) is None for _ in range(5))
        assert isinstance(source, ReconnectingSource) and not source.connected


def test_a_flapping_server_still_backs_off_exponentially() -> None:
    """A peer that accepts and hangs up at once must not be reconnected at a fixed rate."""
    listener = socket.create_server(("127.0.0.1", 0))
    port = listener.getsockname()[1]
    stop = threading.Event()

    def flap() -> None:
        listener.settimeout(0.2)
        while not stop.is_set():
            try:
                conn, _ = listener.accept()
            except TimeoutError:
                continue
            conn.close()

    server = threading.Thread(target=flap, daemon=True)
    server.start()
    clock = StepClock()
    opens_at: list[float] = []

    class CountingTcp(TcpSource):
        def open(self) -> None:
            opens_at.append(clock.now)
            super().open()

    source = ReconnectingSource(
        CountingTcp(TcpSettings("127.0.0.1", port)),
        backoff=Backoff(initial_s=0.5, factor=2.0, max_s=4.0),
        clock=clock,
    )
    with source:
        for _ in range(60):
            assert source.read(1.0) is None
    stop.set()
    server.join(5)
    listener.close()
    gaps = [b - a for a, b in itertools.pairwise(opens_at)]
    assert gaps[:5] == pytest.approx([0.5, 1.0, 2.0, 4.0, 4.0])
