"""Keep a byte source open across unplug, disappearance and connection loss.

:class:`ReconnectingSource` wraps any :class:`ByteSource`. When the inner source raises
:class:`DeviceLostError` (from ``open``, ``read`` or ``write``) it closes it, waits a capped,
exponentially growing delay (never busy-loops), reopens it and re-sends the receiver set-up
bytes. Each change between connected and disconnected is reported once through
``on_state(active, path)`` so the daemon can send gpsd's DEVICE ``activated`` notices.

Only :class:`DeviceLostError` is retried: any other DeviceError (invalid settings, a CDC-ACM
device given to ``usb:``, no libusb) is permanent and propagates from ``open``/``read``.
After ``close()``, ``read`` raises :class:`EndOfSourceError` so a reader thread stops.

``read(timeout_s)`` never blocks much longer than ``timeout_s`` even while the device is gone:
the back-off is waited out in slices of at most ``timeout_s``, so a reader thread stays
responsive to shutdown. ``close()`` from another thread interrupts a back-off wait.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from markovgps.core.errors import DeviceLostError, EndOfSourceError

from .base import ByteSource, Chunk, Clock, MonotonicClock, WrappedByteSource

log = logging.getLogger(__name__)

StateCallback = Callable[[bool, str], None]


@dataclass(frozen=True, slots=True)
class Backoff:
    """Reconnect delays: ``initial_s``, multiplied by ``factor`` per failure, at most ``max_s``."""

    initial_s: float = 0.5
    factor: float = 2.0
    max_s: float = 30.0

    def delay_s(self, failures: int) -> float:
        """The wait before attempt number ``failures + 1`` (``failures`` >= 1)."""
        return float(min(self.max_s, self.initial_s * self.factor ** max(0, failures - 1)))


DEFAULT_BACKOFF = Backoff()


class ReconnectingSource(WrappedByteSource):
    """A byte source that reopens ``inner`` whenever it is lost, re-sending ``setup``."""

    def __init__(
        self,
        inner: ByteSource,
        setup: Sequence[bytes] = (),
        backoff: Backoff = DEFAULT_BACKOFF,
        on_state: StateCallback | None = None,
        clock: Clock | None = None,
    ) -> None:
        super().__init__(inner)
        self._setup = tuple(setup)
        self._backoff = backoff
        self._on_state = on_state
        self._clock = clock or MonotonicClock()
        self._connected = False
        self._closed = True
        self._failures = 0
        self._retry_at_s = 0.0
        self._ever_connected = False
        self._lock = threading.Lock()
        self.reconnects = 0  # successful reopens after the first open

    @property
    def connected(self) -> bool:
        return self._connected

    def open(self) -> None:
        """Start; the first open is attempted at once, failures go to the back-off schedule."""
        self._clock.reset()
        self._closed = False
        self._failures = 0
        self._try_open()

    def close(self) -> None:
        self._closed = True
        self._clock.interrupt()
        self._drop()

    def fileno(self) -> int | None:
        return self._inner.fileno() if self._connected else None

    def read(self, timeout_s: float) -> Chunk | None:
        if self._closed:
            raise EndOfSourceError(f"{self.path}: closed")
        if not self._connected:
            wait_s = self._retry_at_s - self._clock.now_s()
            if wait_s > 0.0:
                self._clock.wait_s(min(wait_s, timeout_s))
                return None
            if not self._try_open():
                return None
        try:
            chunk = self._inner.read(timeout_s)
        except DeviceLostError as err:
            self._lost(err)
            return None
        if chunk is not None:
            self._failures = 0  # the link works: the next loss starts the back-off afresh
        return chunk

    def write(self, data: bytes) -> None:
        """Send now if connected; while disconnected the bytes are dropped (logged)."""
        if not self._connected:
            log.warning("%s: not connected, %d bytes not sent", self.path, len(data))
            return
        try:
            with self._lock:
                self._inner.write(data)
        except DeviceLostError as err:
            self._lost(err)

    def _try_open(self) -> bool:
        try:
            self._inner.open()
            with self._lock:
                for command in self._setup:
                    self._inner.write(command)
        except DeviceLostError as err:
            self._inner.close()
            self._failures += 1
            delay_s = self._backoff.delay_s(self._failures)
            self._retry_at_s = self._clock.now_s() + delay_s
            log.info("%s: unavailable (%s); retry in %.1f s", self.path, err, delay_s)
            return False
        if self._ever_connected:
            self.reconnects += 1
        self._ever_connected = True
        self._set_state(True)
        return True

    def _lost(self, err: DeviceLostError) -> None:
        log.warning("%s: lost (%s); reconnecting", self.path, err)
        self._drop()
        # A device that opens but fails before delivering anything backs off like one that
        # does not open at all, so a flapping device cannot make us spin.
        self._failures += 1
        self._retry_at_s = self._clock.now_s() + self._backoff.delay_s(self._failures)

    def _drop(self) -> None:
        self._inner.close()
        self._set_state(False)

    def _set_state(self, active: bool) -> None:
        if active == self._connected:
            return
        self._connected = active
        if self._on_state is not None:
            try:
                self._on_state(active, self.path)
            except Exception:  # a listener bug must not kill the reader
                log.exception("%s: state callback failed", self.path)
