"""Byte sources (serial, USB, TCP, replay) and epoch sources (upstream gpsd, sim).

``open_source(uri)`` builds the source a device URI names (see :mod:`.uri` for every scheme
and option) without opening it; the interface is in :mod:`.base`. Live byte sources come
wrapped in :class:`ReconnectingSource` (pass ``setup`` bytes to re-send after each open and
``on_state`` to hear about (de)activation); replays are not wrapped.

Schemes map to their sources in one table, :data:`BACKENDS`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, cast

from markovgps.core.errors import DeviceError

from .base import ByteSource, Chunk, Clock, EpochSource, MonotonicClock, SourceBase
from .reconnect import DEFAULT_BACKOFF, Backoff, ReconnectingSource, StateCallback
from .uri import (
    DeviceUri,
    GpsdSettings,
    ReplaySettings,
    SerialSettings,
    SimSettings,
    TcpSettings,
    UsbSettings,
    parse,
)

__all__ = [
    "BACKENDS",
    "Backoff",
    "ByteSource",
    "Chunk",
    "Clock",
    "DeviceUri",
    "EpochSource",
    "MonotonicClock",
    "OpenOptions",
    "ReconnectingSource",
    "SourceBase",
    "StateCallback",
    "open_source",
    "parse",
]


@dataclass(frozen=True, slots=True)
class OpenOptions:
    """What :func:`open_source` passes every backend besides the URI's settings."""

    setup: Sequence[bytes] = ()
    on_state: StateCallback | None = None
    backoff: Backoff = DEFAULT_BACKOFF
    usb_backend: Any = None


# One factory per scheme. Each imports its module when called: the package must not pull
# in pyusb/pyserial (nor recording.py, a cycle) for sources that are not used.
def _serial(device: DeviceUri, options: OpenOptions) -> ByteSource:
    from .serialport import SerialSource

    return SerialSource(cast(SerialSettings, device.settings))


def _usb(device: DeviceUri, options: OpenOptions) -> ByteSource:
    from .usbftdi import UsbFtdiSource

    return UsbFtdiSource(cast(UsbSettings, device.settings), backend=options.usb_backend)


def _tcp(device: DeviceUri, options: OpenOptions) -> ByteSource:
    from .tcp import TcpSource

    return TcpSource(cast(TcpSettings, device.settings))


def _gpsd(device: DeviceUri, options: OpenOptions) -> EpochSource:
    from .gpsd_upstream import GpsdSource  # reconnects by itself (it re-sends its ?WATCH)

    settings = cast(GpsdSettings, device.settings)
    return GpsdSource(settings, backoff=options.backoff, on_state=options.on_state)


def _replay(device: DeviceUri, options: OpenOptions) -> ByteSource | EpochSource:
    from markovgps.drivers.rinex.text import is_rinex_observation

    settings = cast(ReplaySettings, device.settings)
    if settings.nav_path is not None or is_rinex_observation(settings.path):
        from markovgps.drivers.rinex.session import RinexSource  # the reader: only for RINEX

        return RinexSource(settings)
    from .replay import ReplaySource

    return ReplaySource(settings)


def _sim(device: DeviceUri, options: OpenOptions) -> ByteSource:
    from .sim import SimSource

    return SimSource(cast(SimSettings, device.settings))


#: scheme -> the factory of its source (python-can's BACKENDS table is the model). A new
#: source is a module in this package, its settings in :mod:`.uri`, and one entry here.
BACKENDS: dict[str, Callable[[DeviceUri, OpenOptions], ByteSource | EpochSource]] = {
    "serial": _serial,
    "usb": _usb,
    "tcp": _tcp,
    "gpsd": _gpsd,
    "replay": _replay,
    "sim": _sim,
}


def open_source(
    uri: str | DeviceUri,
    setup: Sequence[bytes] = (),
    on_state: StateCallback | None = None,
    backoff: Backoff = DEFAULT_BACKOFF,
    usb_backend: Any = None,
) -> ByteSource | EpochSource:
    """The (unopened) source for ``uri``; raises UriError for a bad URI.

    ``setup`` is written after every open of a live byte source (receiver configuration);
    the gpsd source sends its own ?WATCH. ``usb_backend`` is a pyusb backend (tests). Live
    byte sources come wrapped in :class:`ReconnectingSource`; with ``dcol_poll`` the receiver is
    polled inside it (:class:`~markovgps.drivers.sources.dcol_poll.DcolPollingSource`).
    """
    device = parse(uri) if isinstance(uri, str) else uri
    factory = BACKENDS.get(device.scheme)
    if factory is None:
        raise DeviceError(f"{device.text}: no source for the scheme {device.scheme!r}")
    options = OpenOptions(setup, on_state, backoff, usb_backend)
    source = factory(device, options)
    settings = device.settings
    poll_s = None
    if isinstance(settings, SerialSettings | UsbSettings | TcpSettings):
        poll_s = settings.dcol_poll_s
    if poll_s is not None and isinstance(source, ByteSource):
        from .dcol_poll import DcolPollingSource

        source = DcolPollingSource(source, poll_s)
    if isinstance(source, ByteSource) and source.live:
        return ReconnectingSource(source, setup, backoff, on_state)
    return source
