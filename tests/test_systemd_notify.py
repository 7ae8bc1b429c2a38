"""sd_notify and the watchdog against a real AF_UNIX datagram socket."""

from __future__ import annotations

import asyncio
import os
import socket
from collections.abc import Iterator
from pathlib import Path

import pytest

from markovgps.daemon.service import sdnotify


@pytest.fixture
def notify_socket(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, socket.socket]]:
    path = Path(tmp_path_factory.mktemp("n")) / "notify"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(path))
    sock.settimeout(5.0)
    yield str(path), sock
    sock.close()


def test_ready_status_stopping_watchdog(
    notify_socket: tuple[str, socket.socket], monkeypatch: pytest.MonkeyPatch
) -> None:
    path, sock = notify_socket
    monkeypatch.setenv("NOTIFY_SOCKET", path)
    assert sdnotify.ready("serving 1 device")
    assert sock.recv(4096) == b"READY=1\nSTATUS=serving 1 device"
    assert sdnotify.status("waiting for device")
    assert sock.recv(4096) == b"STATUS=waiting for device"
    assert sdnotify.watchdog_ping()
    assert sock.recv(4096) == b"WATCHDOG=1"
    assert sdnotify.stopping()
    assert sock.recv(4096) == b"STOPPING=1"


def test_abstract_socket_name(monkeypatch: pytest.MonkeyPatch) -> None:
    name = f"markovgps-test-{os.getpid()}"
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
        sock.bind("\0" + name)
        sock.settimeout(5.0)
        monkeypatch.setenv("NOTIFY_SOCKET", "@" + name)
        assert sdnotify.ready()
        assert sock.recv(4096) == b"READY=1"


def test_without_or_with_a_bad_notify_socket_nothing_is_sent(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.delenv("NOTIFY_SOCKET", raising=False)
    assert not sdnotify.ready()
    monkeypatch.setenv("NOTIFY_SOCKET", "relative/path")
    assert not sdnotify.ready()
    monkeypatch.setenv("NOTIFY_SOCKET", str(tmp_path / "nobody-listens"))
    assert not sdnotify.ready()  # logged, not raised


def test_watchdog_period_honours_watchdog_pid() -> None:
    env = {"WATCHDOG_USEC": "20000000"}
    assert sdnotify.watchdog_period_s(env) == 20.0
    assert sdnotify.watchdog_period_s({**env, "WATCHDOG_PID": str(os.getpid())}) == 20.0
    assert sdnotify.watchdog_period_s({**env, "WATCHDOG_PID": "1"}) is None
    assert sdnotify.watchdog_period_s({"WATCHDOG_USEC": "0"}) is None
    assert sdnotify.watchdog_period_s({"WATCHDOG_USEC": "x"}) is None
    assert sdnotify.watchdog_period_s({}) is None


def test_watchdog_loop_pings_while_alive(notify_socket: tuple[str, socket.socket]) -> None:
    path, sock = notify_socket
    env = {"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "100000"}  # pings every 50 ms
    alive_answers: list[bool] = []

    def is_alive() -> bool:
        alive_answers.append(len(alive_answers) < 3)
        return alive_answers[-1]

    async def body() -> None:
        task = asyncio.ensure_future(sdnotify.watchdog_loop(is_alive, environ=env))
        while len(alive_answers) < 6:
            await asyncio.sleep(0.01)
        task.cancel()

    asyncio.run(asyncio.wait_for(body(), 20.0))
    sock.settimeout(0.5)
    received = []
    try:
        while True:
            received.append(sock.recv(4096))
    except TimeoutError:
        pass
    assert received == [b"WATCHDOG=1"] * 3  # no ping once the pipeline said it is stuck


def test_watchdog_loop_returns_without_a_watchdog() -> None:
    asyncio.run(asyncio.wait_for(sdnotify.watchdog_loop(environ={}), 5.0))
