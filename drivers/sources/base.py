"""The interface every byte source (serial, USB, TCP, replay) and epoch source (gpsd) offers.

A source is synchronous and is driven by one reader at a time (a thread, or the event loop
while ``fileno()`` has a descriptor):

* ``open()`` acquires the device (raises :class:`~markovgps.core.errors.DeviceError`);
* ``read(timeout_s)`` returns the next item, or ``None`` when nothing arrived within
  ``timeout_s`` seconds (idle is not an error); ``read(0)`` of a source with a ``fileno()``
  does not block (what is there, or ``None``). It raises
  :class:`~markovgps.core.errors.DeviceLostError` when the device went away (unplug, EOF,
  connection reset; reopening may help) and :class:`~markovgps.core.errors.EndOfSourceError` when a
  finite source (a replay) is done;
* ``write(data)`` sends receiver set-up bytes (a replay discards them); it may be called from
  another thread than the reader;
* ``close()`` is idempotent and may be called from another thread to stop a blocked reader;
* ``fileno()`` is a descriptor that becomes readable when ``read`` has data, for
  ``loop.add_reader``; ``None`` when the OS gives none (USB, replay) or the source is closed.
  It can change after a reopen, so query it again after a state change;
* ``live`` is False for replays and simulations (the daemon then reports TPV status 8);
* ``path`` is the string shown as gpsd's DEVICE ``path``; ``serial_line`` the line settings
  it shows (``PTY_LINE`` for a replay or a simulation, as behind gpsfake's pty);
* optional capabilities, with defaults here: ``date_hint`` (the day a replayed session was
  recorded, for two-digit years and GPS week rollovers), ``has_truth`` / ``truth(time_s)``
  (where a simulated antenna really was) and ``fraction_done`` (how far a replay is).

A :class:`ByteSource` yields :class:`Chunk` values (raw receiver bytes, never parsed here); an
:class:`EpochSource` yields :class:`~markovgps.drivers.epoch.Epoch` values directly (an
upstream gpsd speaks JSON, not receiver bytes).
"""

from __future__ import annotations

import abc
import threading
import time
from dataclasses import dataclass
from datetime import date
from types import TracebackType
from typing import Protocol, Self

from ..epoch import Epoch
from .uri import LineSettings

# What gpsfake's pty reports (its default ``--speed`` 4800, 8N1): the serial line a replay or a
# simulation shows in gpsd's DEVICE, as gpsd fed by gpsfake would show it.
PTY_LINE = LineSettings(baud=4800, parity="N", stopbits=1.0)


@dataclass(frozen=True, slots=True)
class Chunk:
    """Raw bytes as they arrived, with their receive time.

    ``rx_time_s`` is POSIX seconds: the wall clock at receipt for live sources, the recorded
    receive time for replays of our recordings, a synthetic clock for other replays (see
    :mod:`markovgps.drivers.sources.replay`).
    """

    data: bytes
    rx_time_s: float


class Clock(Protocol):
    """Time for pacing: ``now_s()`` is monotonic seconds, ``wait_s(s)`` sleeps up to ``s``.

    ``wait_s`` returns early (True) when the waiter was interrupted by ``interrupt()``.
    Injected so that tests of pacing need not sleep or patch ``time``.
    """

    def now_s(self) -> float: ...

    def wait_s(self, duration_s: float) -> bool: ...

    def interrupt(self) -> None: ...

    def reset(self) -> None: ...


def due_now(clock: Clock, due_s: float, timeout_s: float) -> bool:
    """Pacing of a replay: wait until ``due_s`` (the clock's seconds) if that is within
    ``timeout_s``; True when the item is due now, False when the wait ended first (the
    timeout, or ``interrupt()`` from ``close()``)."""
    wait_s = due_s - clock.now_s()
    if wait_s <= 0.0:
        return True
    if wait_s > timeout_s:
        clock.wait_s(timeout_s)
        return False
    return not clock.wait_s(wait_s)


class MonotonicClock:
    """The real clock: ``time.monotonic`` and an interruptible ``threading.Event`` wait."""

    def __init__(self) -> None:
        self._event = threading.Event()

    def now_s(self) -> float:
        return time.monotonic()

    def wait_s(self, duration_s: float) -> bool:
        if duration_s <= 0.0:
            return self._event.is_set()
        return self._event.wait(duration_s)

    def interrupt(self) -> None:
        self._event.set()

    def reset(self) -> None:
        self._event.clear()


class SourceBase(abc.ABC):
    """What byte and epoch sources have in common; a context manager (open on enter)."""

    @property
    @abc.abstractmethod
    def path(self) -> str:
        """The device path as gpsd's DEVICE ``path`` shows it (a device URI or tty path)."""

    @property
    def live(self) -> bool:
        """False for replays and simulations."""
        return True

    @property
    def connected(self) -> bool:
        """True while the device is there (after ``open``). A reconnecting source opens even
        when the device is absent, and says so here."""
        return True

    @property
    def date_hint(self) -> date | None:
        """The day the session was recorded, when the source knows it (a replayed gpsd log's
        ``# Date:``); None for live receivers, which say the date themselves."""
        return None

    @property
    def has_truth(self) -> bool:
        """True when :meth:`truth` knows where the antenna was (a simulated source)."""
        return False

    @property
    def fraction_done(self) -> float | None:
        """The share (0..1) of a finite source delivered so far (a replayed file), for
        progress; None when the source does not know its size (a live receiver)."""
        return None

    def truth(self, time_s: float) -> tuple[float, float, float] | None:
        """Where the antenna really was at epoch time ``time_s`` (POSIX s), as (lat_deg,
        lon_deg, height above the ellipsoid m): known only to a simulated source."""
        del time_s
        return None

    @property
    def serial_line(self) -> LineSettings | None:
        """The serial line's settings (DEVICE ``bps``/``parity``/``stopbits``); None when the
        source is no serial line (TCP, gpsd), as gpsd leaves those members out then."""
        return None

    @abc.abstractmethod
    def open(self) -> None:
        """Acquire the device; raises DeviceError (DeviceLostError if it may come back)."""

    @abc.abstractmethod
    def close(self) -> None:
        """Release the device; idempotent, callable from another thread."""

    def write(self, data: bytes) -> None:
        """Send bytes to the receiver (set-up commands). Default: unsupported, dropped."""
        del data

    def fileno(self) -> int | None:
        """A readable-when-data descriptor for ``loop.add_reader``, or None."""
        return None

    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.path!r})"


class ByteSource(SourceBase):
    """A source of raw receiver bytes."""

    @abc.abstractmethod
    def read(self, timeout_s: float) -> Chunk | None:
        """The next chunk, or None after ``timeout_s`` seconds of silence."""


class EpochSource(SourceBase):
    """A source of already decoded epochs (an upstream gpsd, a simulation)."""

    @abc.abstractmethod
    def read(self, timeout_s: float) -> Epoch | None:
        """The next epoch, or None after ``timeout_s`` seconds without one."""


class WrappedByteSource(ByteSource):
    """A byte source around another one (``inner``): what describes the device (path,
    liveness, date hint, truth) is the inner source's. Subclasses add behaviour to
    ``open``/``read``/``close``."""

    def __init__(self, inner: ByteSource) -> None:
        self._inner = inner

    @property
    def path(self) -> str:
        return self._inner.path

    @property
    def live(self) -> bool:
        return self._inner.live

    @property
    def connected(self) -> bool:
        return self._inner.connected

    @property
    def date_hint(self) -> date | None:
        return self._inner.date_hint

    @property
    def has_truth(self) -> bool:
        return self._inner.has_truth

    def truth(self, time_s: float) -> tuple[float, float, float] | None:
        return self._inner.truth(time_s)

    @property
    def serial_line(self) -> LineSettings | None:
        return self._inner.serial_line
