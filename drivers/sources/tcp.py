"""A TCP client reading raw receiver bytes (``tcp://host:port``).

For receivers and serial servers that stream NMEA or binary over TCP (ser2net, Trimble
NetR9 I/O ports). EOF or a reset connection raises :class:`DeviceLostError`, so the
reconnecting wrapper reconnects.
"""

from __future__ import annotations

import contextlib
import logging
import select
import socket
import threading
import time

from markovgps.core.errors import DeviceLostError

from .base import ByteSource, Chunk
from .uri import TcpSettings

log = logging.getLogger(__name__)

READ_MAX_BYTES = 65536


class TcpSource(ByteSource):
    """Bytes from a TCP stream; ``fileno`` is the socket."""

    def __init__(self, settings: TcpSettings, name: str | None = None) -> None:
        self._settings = settings
        self._name = name or f"tcp://{_host_text(settings.host)}:{settings.port}"
        self._sock: socket.socket | None = None
        self._lock = threading.Lock()

    @property
    def path(self) -> str:
        return self._name

    def open(self) -> None:
        s = self._settings
        try:
            sock = socket.create_connection((s.host, s.port), timeout=s.connect_timeout_s)
        except OSError as err:
            raise DeviceLostError(f"{self._name}: cannot connect: {err}") from err
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_KEEPALIVE, 1)
        sock.settimeout(s.connect_timeout_s)  # bounds sendall; reads go through select
        with self._lock:
            self._sock = sock
        log.info("connected to %s", self._name)

    def close(self) -> None:
        with self._lock:
            sock, self._sock = self._sock, None
        if sock is not None:
            with contextlib.suppress(OSError):
                sock.shutdown(socket.SHUT_RDWR)
            sock.close()

    def fileno(self) -> int | None:
        sock = self._sock
        return None if sock is None else sock.fileno()

    def read(self, timeout_s: float) -> Chunk | None:
        sock = self._sock
        if sock is None:
            raise DeviceLostError(f"{self._name}: not connected")
        try:
            ready, _, _ = select.select([sock], [], [], max(0.0, timeout_s))
            if not ready:
                return None
            data = sock.recv(READ_MAX_BYTES)
        except (OSError, ValueError) as err:  # ValueError: fd -1 after a concurrent close
            raise DeviceLostError(f"{self._name}: read failed: {err}") from err
        if not data:
            raise DeviceLostError(f"{self._name}: connection closed by peer")
        return Chunk(data, time.time())

    def write(self, data: bytes) -> None:
        with self._lock:
            sock = self._sock
            if sock is None:
                raise DeviceLostError(f"{self._name}: not connected")
            try:
                sock.sendall(data)
            except OSError as err:
                raise DeviceLostError(f"{self._name}: write failed: {err}") from err


def _host_text(host: str) -> str:
    return f"[{host}]" if ":" in host else host
