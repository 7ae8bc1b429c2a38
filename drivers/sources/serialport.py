"""A serial receiver through pyserial (a tty, a USB-serial adapter, a pty in tests).

Unplug shows up in three ways, all mapped to :class:`DeviceLostError` so the reconnecting
wrapper reopens the same path (use ``/dev/serial/by-id/...`` to survive renumbering):
``SerialException`` ("device reports readiness to read but returned no data"), ``OSError``
EIO from the read, and a failed open of a path that is gone.
"""

from __future__ import annotations

import contextlib
import logging
import os
import threading
import time

import serial

from markovgps.core.errors import DeviceError, DeviceLostError

from .base import ByteSource, Chunk
from .uri import LineSettings, SerialSettings

log = logging.getLogger(__name__)

_STOPBITS = {1.0: serial.STOPBITS_ONE, 1.5: serial.STOPBITS_ONE_POINT_FIVE, 2.0: 2}
READ_MAX_BYTES = 4096
WRITE_TIMEOUT_S = 2.0


class SerialSource(ByteSource):
    """Raw bytes from a tty; ``read`` returns what arrived, up to ``READ_MAX_BYTES``."""

    def __init__(self, settings: SerialSettings, name: str | None = None) -> None:
        self._settings = settings
        self._name = name or f"serial:{settings.path}"
        self._port: serial.Serial | None = None
        self._timeout_s: float | None = None
        self._lock = threading.Lock()  # open/close/write against each other

    @property
    def path(self) -> str:
        return self._settings.path

    @property
    def serial_line(self) -> LineSettings:
        return self._settings.line

    def open(self) -> None:
        s = self._settings
        port = serial.Serial()
        port.port = s.path
        port.baudrate = s.line.baud
        port.parity = s.line.parity
        port.stopbits = _STOPBITS[s.line.stopbits]
        port.bytesize = s.line.bytesize
        port.rtscts = s.rtscts
        port.xonxoff = s.xonxoff
        port.exclusive = s.exclusive
        port.timeout = 0.5
        port.write_timeout = WRITE_TIMEOUT_S
        try:
            port.open()
        except serial.SerialException as err:
            raise DeviceLostError(f"{self._name}: cannot open: {err}") from err
        except ValueError as err:
            raise DeviceError(f"{self._name}: invalid settings: {err}") from err
        with self._lock:
            self._port = port
            self._timeout_s = 0.5
        log.info(
            "opened %s at %d %d%s%g",
            s.path,
            s.line.baud,
            s.line.bytesize,
            s.line.parity,
            s.line.stopbits,
        )

    def close(self) -> None:
        with self._lock:
            port, self._port = self._port, None
        if port is not None:
            with contextlib.suppress(OSError, serial.SerialException):  # already gone
                port.cancel_read()
            try:
                port.close()
            except (OSError, serial.SerialException) as err:
                log.debug("%s: close: %s", self._name, err)

    def fileno(self) -> int | None:
        port = self._port
        if port is None or not port.is_open:
            return None
        return int(port.fileno())

    def read(self, timeout_s: float) -> Chunk | None:
        """What arrived within ``timeout_s``; ``timeout_s <= 0`` is one non-blocking read of
        whatever is there (the event loop's read when ``fileno`` became readable)."""
        port = self._port
        if port is None:
            raise DeviceLostError(f"{self._name}: not open")
        if timeout_s <= 0.0:
            return self._read_available(port)
        try:
            if timeout_s != self._timeout_s:
                port.timeout = timeout_s
                self._timeout_s = timeout_s
            first = port.read(1)
            if not first:
                return None
            waiting = port.in_waiting
            rest = port.read(min(waiting, READ_MAX_BYTES - 1)) if waiting else b""
        except (serial.SerialException, OSError, TypeError, AttributeError) as err:
            # pyserial raises TypeError/AttributeError when close() raced with the read.
            raise DeviceLostError(f"{self._name}: read failed: {err}") from err
        return Chunk(bytes(first) + bytes(rest), time.time())

    def _read_available(self, port: serial.Serial) -> Chunk | None:
        # pyserial opens the tty non-blocking: one os.read instead of pyserial's select,
        # read(1), TIOCINQ and read(rest)
        try:
            data = os.read(port.fileno(), READ_MAX_BYTES)
        except BlockingIOError:
            return None
        except (OSError, TypeError, AttributeError, serial.SerialException) as err:
            raise DeviceLostError(f"{self._name}: read failed: {err}") from err
        if not data:  # a tty that is gone reads as ready with nothing in it
            raise DeviceLostError(f"{self._name}: read failed: device returned no data")
        return Chunk(data, time.time())

    def write(self, data: bytes) -> None:
        with self._lock:
            port = self._port
            if port is None:
                raise DeviceLostError(f"{self._name}: not open")
            try:
                port.write(data)
                port.flush()
            except (serial.SerialException, OSError) as err:
                raise DeviceLostError(f"{self._name}: write failed: {err}") from err
