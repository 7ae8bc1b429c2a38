"""Byte sources (serial, USB, TCP, replay) and epoch sources (upstream gpsd, sim).

``open_source(uri)`` builds the source a device URI names (see :mod:`.uri` for every scheme
and option) without opening it; the interface is in :mod:`.base`. Live byte sources come
wrapped in :class:`ReconnectingSource` (pass ``setup`` bytes to re-send after each open and
``on_state`` to hear about (de)activation); replays are not wrapped.

The ``sim:`` scheme is built by :data:`SIM_FACTORY`, a module path whose ``open_sim_source(
uri: DeviceUri) -> ByteSource | EpochSource`` the simulation module provides.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Sequence
from typing import Any, cast

from markovgps.core.errors import DeviceError

from .base import ByteSource, Chunk, Clock, EpochSource, MonotonicClock, SourceBase
from .reconnect import DEFAULT_BACKOFF, Backoff, ReconnectingSource, StateCallback
from .uri import (
    DeviceUri,
    GpsdSettings,
    ReplaySettings,
    SerialSettings,
    TcpSettings,
    UsbSettings,
    parse,
)

__all__ = [
    "Backoff",
    "ByteSource",
    "Chunk",
    "Clock",
    "DeviceUri",
    "EpochSource",
    "MonotonicClock",
    "ReconnectingSource",
    "SourceBase",
    "StateCallback",
    "open_source",
    "parse",
]

# The hook for the lead's simulator: module providing open_sim_source(uri) -> source.
SIM_FACTORY = "markovgps.drivers.sources.sim"


def open_source(
    uri: str | DeviceUri,
    setup: Sequence[bytes] = (),
    on_state: StateCallback | None = None,
    backoff: Backoff = DEFAULT_BACKOFF,
    usb_backend: Any = None,
) -> ByteSource | EpochSource:
    """The (unopened) source for ``uri``; raises UriError for a bad URI.

    ``setup`` is written after every open of a live byte source (receiver configuration);
    the gpsd source sends its own ?WATCH. ``usb_backend`` is a pyusb backend (tests).
    """
    device = parse(uri) if isinstance(uri, str) else uri
    s = device.settings
    inner: ByteSource
    # Imported here: the package must not pull in pyusb/pyserial, nor recording.py (a cycle).
    if isinstance(s, ReplaySettings):
        from markovgps.drivers.rinex.text import is_rinex_observation

        if s.nav_path is not None or is_rinex_observation(s.path):
            from markovgps.drivers.rinex.session import RinexSource  # only for RINEX

            return RinexSource(s)
        from .replay import ReplaySource

        return ReplaySource(s)
    if isinstance(s, GpsdSettings):
        from .gpsd_upstream import GpsdSource

        return GpsdSource(s, backoff=backoff, on_state=on_state)
    if isinstance(s, SerialSettings):
        from .serialport import SerialSource

        inner = SerialSource(s)
    elif isinstance(s, UsbSettings):
        from .usbftdi import UsbFtdiSource

        inner = UsbFtdiSource(s, backend=usb_backend)
    elif isinstance(s, TcpSettings):
        from .tcp import TcpSource

        inner = TcpSource(s)
    else:
        return _open_sim(device)
    return ReconnectingSource(inner, setup, backoff, on_state)


def _open_sim(device: DeviceUri) -> ByteSource | EpochSource:
    try:
        module = importlib.import_module(SIM_FACTORY)
    except ModuleNotFoundError as err:
        if err.name != SIM_FACTORY:
            raise
        raise DeviceError(f"{device.text}: the simulator ({SIM_FACTORY}) is not built") from err
    factory = cast(Callable[[DeviceUri], ByteSource | EpochSource], module.open_sim_source)
    return factory(device)
