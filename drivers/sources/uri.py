"""Device URIs: one text form that names any source and its settings.

``parse(text)`` returns a frozen :class:`DeviceUri` whose ``settings`` is a typed, validated
value for its scheme; a bad URI raises :class:`~markovgps.core.errors.UriError` naming the
valid schemes or options. Options follow ``?`` as ``key=value`` pairs joined by ``&``; each may
appear once; values may be percent-encoded (write a ``?`` in a path as ``%3F``).

Schemes, options and defaults
-----------------------------

``serial:PATH`` -- a tty through pyserial, e.g. ``serial:/dev/ttyUSB0?baud=9600&parity=N``.
Use a ``/dev/serial/by-id/...`` path to find the same receiver again after a replug.

===========  ============================================  =======
option       meaning                                       default
===========  ============================================  =======
baud         line speed, bits/s (positive integer)         9600
parity       N, E, O, M or S                               N
stopbits     1, 1.5 or 2                                   1
bytesize     5, 6, 7 or 8                                  8
rtscts       hardware flow control, 0 or 1                 0
xonxoff      software flow control, 0 or 1                 0
exclusive    take an advisory flock on the tty, 0 or 1     1
dcol_poll    poll a Trimble Data Collector receiver (a     off
             4000) every this many seconds: GETRAW and
             GETSVDATA (:mod:`.dcol_poll`)
===========  ============================================  =======

``usb:VID:PID[:SERIAL]`` -- raw USB through pyusb (FTDI vendor mode), hex ids, e.g.
``usb:099e:0121?serial=FT1234&baud=38400``. A CDC-ACM device is a tty: use ``serial:``.

===========  ============================================  =======
option       meaning                                       default
===========  ============================================  =======
serial       USB iSerialNumber to match (same as :SERIAL)  any
baud         line speed, bits/s                            9600
parity       N, E, O, M or S                               N
stopbits     1, 1.5 or 2                                   1
bytesize     7 or 8                                        8
latency_ms   FTDI latency timer, 1..255 ms                 16
interface    USB interface number                          0
dcol_poll    as for serial:                                off
===========  ============================================  =======

``tcp://HOST:PORT`` -- a TCP client reading raw receiver bytes (NMEA or binary) from a
receiver or a serial server (ser2net, NetR9 ports).

===============  =====================================  =======
option           meaning                                default
===============  =====================================  =======
connect_timeout  seconds to wait for the connection     5
dcol_poll        as for serial:                         off
===============  =====================================  =======

``gpsd://[HOST[:PORT]]`` -- an upstream gpsd; its TPV/SKY/GST reports become epochs.
Host defaults to 127.0.0.1, port to 2947.

===============  =====================================  ===========
option           meaning                                default
===============  =====================================  ===========
device           watch only this upstream device path   all devices
connect_timeout  seconds to wait for the connection     5
===============  =====================================  ===========

``replay:PATH`` -- a gpsd ``.log``, a plain capture, one of our recordings or a RINEX
observation file (detected from the content; ``.gz`` RINEX too). A relative PATH is relative
to the working directory. A RINEX file's fixes are computed from its observations and a
navigation file: ``nav``, else the one beside it with the conventional name (see
:mod:`markovgps.drivers.rinex.session`).

===========  ==============================================================  =======
option       meaning                                                         default
===========  ==============================================================  =======
speed        pacing factor: 1 = real time, 2 = twice as fast, inf = no       1
             waiting at all
loop         how many times to play the file: a count >= 1, or forever       1
rate         bytes/s for files without receive times (gpsd logs, plain       480
             captures); 480 B/s is 4800 baud 8N1, NMEA-0183's line rate
chunk        largest chunk delivered at once, bytes                          256
nav          RINEX navigation file for a RINEX observation file (implies     beside
             RINEX: the file is read as one)                                 it
===========  ==============================================================  =======

``sim:`` -- the built-in simulator (implemented by the simulation module), e.g.
``sim:?seed=1&motion=static``.

===========  =====================================  =======
option       meaning                                default
===========  =====================================  =======
seed         random seed (integer)                  1
motion       static walk drive city stop-and-go     static
speed        pace: real time times this; ``inf`` =  1
             as fast as the reader takes epochs
===========  =====================================  =======
"""

from __future__ import annotations

import math
import urllib.parse
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TypeVar

from markovgps.core.errors import UriError

SCHEMES = ("serial", "usb", "tcp", "gpsd", "replay", "sim")
PARITIES = ("N", "E", "O", "M", "S")
SIM_MOTIONS = ("static", "walk", "drive", "city", "stop-and-go")
TRIMBLE_USB_VENDOR_ID = 0x099E
GPSD_DEFAULT_PORT = 2947


@dataclass(frozen=True, slots=True)
class LineSettings:
    """Asynchronous serial line settings (baud in bits/s; stopbits 1, 1.5 or 2)."""

    baud: int = 9600
    parity: str = "N"
    stopbits: float = 1.0
    bytesize: int = 8


@dataclass(frozen=True, slots=True)
class SerialSettings:
    path: str
    line: LineSettings = LineSettings()
    rtscts: bool = False
    xonxoff: bool = False
    exclusive: bool = True
    dcol_poll_s: float | None = None  # poll a Data Collector receiver this often


@dataclass(frozen=True, slots=True)
class UsbSettings:
    vendor_id: int
    product_id: int
    serial_number: str | None = None
    line: LineSettings = LineSettings()
    latency_ms: int = 16
    interface: int = 0
    dcol_poll_s: float | None = None


@dataclass(frozen=True, slots=True)
class TcpSettings:
    host: str
    port: int
    connect_timeout_s: float = 5.0
    dcol_poll_s: float | None = None


@dataclass(frozen=True, slots=True)
class GpsdSettings:
    host: str = "127.0.0.1"
    port: int = GPSD_DEFAULT_PORT
    device: str | None = None
    connect_timeout_s: float = 5.0


@dataclass(frozen=True, slots=True)
class ReplaySettings:
    """``speed`` is a factor on real time (``math.inf``: no pacing); ``loop`` is the number of
    plays (``None``: forever); ``rate_bytes_per_s`` paces files that carry no receive times;
    ``nav_path`` is the navigation file of a RINEX observation file. ``more_paths``: the
    further parts of a rotated recording (``replay`` takes several files; the URI form names
    one)."""

    path: str
    speed: float = 1.0
    loop: int | None = 1
    rate_bytes_per_s: float = 480.0
    chunk_bytes: int = 256
    nav_path: str | None = None
    more_paths: tuple[str, ...] = ()  # recordings replayed after ``path`` as one session

    @property
    def paths(self) -> tuple[str, ...]:
        """Every file of the session, in replay order."""
        return (self.path, *self.more_paths)


@dataclass(frozen=True, slots=True)
class SimSettings:
    seed: int = 1
    motion: str = "static"
    speed: float = 1.0


Settings = SerialSettings | UsbSettings | TcpSettings | GpsdSettings | ReplaySettings | SimSettings


@dataclass(frozen=True, slots=True)
class DeviceUri:
    """A parsed device URI: its scheme, its original text and its validated settings."""

    scheme: str
    text: str
    settings: Settings

    def __str__(self) -> str:
        return self.text


T = TypeVar("T")


class _Options:
    """The ``key=value`` options of one URI, consumed one by one so leftovers are reported."""

    def __init__(self, text: str, scheme: str, query: str, valid: tuple[str, ...]) -> None:
        self._text = text
        self._scheme = scheme
        self._values: dict[str, str] = {}
        for part in query.split("&") if query else []:
            key, sep, value = part.partition("=")
            if not sep or not key:
                raise UriError(f"{text!r}: option {part!r} is not key=value")
            if key not in valid:
                listed = ", ".join(valid) if valid else "none"
                raise UriError(
                    f"{text!r}: unknown option {key!r} for {scheme}: (valid options: {listed})"
                )
            if key in self._values:
                raise UriError(f"{text!r}: option {key!r} given twice")
            self._values[key] = urllib.parse.unquote(value)

    def get(self, key: str, convert: Callable[[str], T], default: T, expected: str) -> T:
        raw = self._values.get(key)
        if raw is None:
            return default
        try:
            return convert(raw)
        except (ValueError, OverflowError):
            raise UriError(
                f"{self._text!r}: bad value {raw!r} for option {key!r} (expected {expected})"
            ) from None


def _positive_int(raw: str) -> int:
    value = int(raw, 10)
    if value <= 0:
        raise ValueError(raw)
    return value


def _int_in(low: int, high: int) -> Callable[[str], int]:
    def convert(raw: str) -> int:
        value = int(raw, 10)
        if not low <= value <= high:
            raise ValueError(raw)
        return value

    return convert


def _flag(raw: str) -> bool:
    if raw not in ("0", "1"):
        raise ValueError(raw)
    return raw == "1"


def _positive_float(raw: str) -> float:
    value = float(raw)
    if not value > 0.0 or math.isnan(value):
        raise ValueError(raw)
    return value


def _finite_positive_float(raw: str) -> float:
    value = _positive_float(raw)
    if math.isinf(value):
        raise ValueError(raw)
    return value


def _choice(choices: tuple[str, ...]) -> Callable[[str], str]:
    def convert(raw: str) -> str:
        if raw not in choices:
            raise ValueError(raw)
        return raw

    return convert


def _non_empty(raw: str) -> str:
    if not raw:
        raise ValueError(raw)
    return raw


def _stopbits(raw: str) -> float:
    value = float(raw)
    if value not in (1.0, 1.5, 2.0):
        raise ValueError(raw)
    return value


def _loop(raw: str) -> int | None:
    return None if raw == "forever" else _positive_int(raw)


def _poll_interval(raw: str) -> float:
    value = _finite_positive_float(raw)
    if not 0.05 <= value <= 3600.0:
        raise ValueError(raw)
    return value


def _dcol_poll(opts: _Options) -> float | None:
    return opts.get("dcol_poll", _poll_interval, None, "seconds, 0.05..3600")


def _line(opts: _Options, bytesizes: tuple[int, ...]) -> LineSettings:
    return LineSettings(
        baud=opts.get("baud", _positive_int, 9600, "a positive integer"),
        parity=opts.get("parity", _choice(PARITIES), "N", "one of " + ", ".join(PARITIES)),
        stopbits=opts.get("stopbits", _stopbits, 1.0, "1, 1.5 or 2"),
        bytesize=opts.get(
            "bytesize", _int_in(min(bytesizes), max(bytesizes)), 8, f"one of {bytesizes}"
        ),
    )


_LINE_OPTIONS = ("baud", "parity", "stopbits", "bytesize")
VALID_OPTIONS: Mapping[str, tuple[str, ...]] = {
    "serial": (*_LINE_OPTIONS, "rtscts", "xonxoff", "exclusive", "dcol_poll"),
    "usb": ("serial", *_LINE_OPTIONS, "latency_ms", "interface", "dcol_poll"),
    "tcp": ("connect_timeout", "dcol_poll"),
    "gpsd": ("device", "connect_timeout"),
    "replay": ("speed", "loop", "rate", "chunk", "nav"),
    "sim": ("seed", "motion", "speed"),
}


def _host_port(
    text: str, rest: str, default_host: str | None, default_port: int | None
) -> tuple[str, int]:
    try:
        split = urllib.parse.urlsplit("//" + rest)
        port = split.port
    except ValueError as err:
        raise UriError(f"{text!r}: bad host:port ({err})") from None
    host = split.hostname or default_host
    if split.path or not host:
        raise UriError(f"{text!r}: expected //HOST:PORT")
    port = port if port is not None else default_port
    if port is None or port == 0:
        raise UriError(f"{text!r}: a port (1..65535) is required")
    return host, port


def _hex16(text: str, raw: str, what: str) -> int:
    try:
        value = int(raw, 16)
    except ValueError:
        value = -1
    if not 0 <= value <= 0xFFFF or not raw:
        raise UriError(f"{text!r}: bad USB {what} {raw!r} (expected 4 hex digits, e.g. 099e)")
    return value


#: A bare path under this folder is a serial device (gpsd's habit): ``/dev/ttyUSB0``.
DEVICE_FOLDER = "/dev/"


def parse(text: str) -> DeviceUri:
    """Parse and validate a device URI; raises UriError with the reason.

    A bare device path (``/dev/ttyUSB0``, options allowed) means ``serial:/dev/ttyUSB0``;
    the result's ``text`` is then the ``serial:`` form.
    """
    if text.startswith(DEVICE_FOLDER):
        text = "serial:" + text
    scheme, colon, rest = text.partition(":")
    if not colon or scheme not in SCHEMES:
        raise UriError(
            f"{text!r}: unknown device URI scheme {scheme!r} "
            f"(valid schemes: {', '.join(s + ':' for s in SCHEMES)})"
        )
    target, _, query = rest.partition("?")
    opts = _Options(text, scheme, query, VALID_OPTIONS[scheme])
    settings: Settings
    if scheme == "serial":
        path = urllib.parse.unquote(target)
        if not path:
            raise UriError(f"{text!r}: serial: needs a device path, e.g. serial:/dev/ttyUSB0")
        settings = SerialSettings(
            path=path,
            line=_line(opts, (5, 6, 7, 8)),
            rtscts=opts.get("rtscts", _flag, False, "0 or 1"),
            xonxoff=opts.get("xonxoff", _flag, False, "0 or 1"),
            exclusive=opts.get("exclusive", _flag, True, "0 or 1"),
            dcol_poll_s=_dcol_poll(opts),
        )
    elif scheme == "usb":
        parts = target.split(":")
        if len(parts) not in (2, 3):
            raise UriError(f"{text!r}: usb: needs VID:PID[:SERIAL], e.g. usb:099e:0121")
        in_path = urllib.parse.unquote(parts[2]) if len(parts) == 3 else None
        in_query = opts.get("serial", str, None, "a serial number")
        if in_path is not None and in_query is not None and in_path != in_query:
            raise UriError(f"{text!r}: two different serial numbers")
        settings = UsbSettings(
            vendor_id=_hex16(text, parts[0], "vendor id"),
            product_id=_hex16(text, parts[1], "product id"),
            serial_number=in_path or in_query,
            line=_line(opts, (7, 8)),
            latency_ms=opts.get("latency_ms", _int_in(1, 255), 16, "1..255"),
            interface=opts.get("interface", _int_in(0, 255), 0, "0..255"),
            dcol_poll_s=_dcol_poll(opts),
        )
    elif scheme == "tcp":
        if not target.startswith("//"):
            raise UriError(f"{text!r}: expected tcp://HOST:PORT")
        host, port = _host_port(text, target[2:], None, None)
        settings = TcpSettings(
            host,
            port,
            opts.get("connect_timeout", _finite_positive_float, 5.0, "seconds > 0"),
            _dcol_poll(opts),
        )
    elif scheme == "gpsd":
        if target and not target.startswith("//"):
            raise UriError(f"{text!r}: expected gpsd://HOST[:PORT]")
        host, port = _host_port(text, target[2:], "127.0.0.1", GPSD_DEFAULT_PORT)
        settings = GpsdSettings(
            host,
            port,
            device=opts.get("device", str, None, "a device path"),
            connect_timeout_s=opts.get(
                "connect_timeout", _finite_positive_float, 5.0, "seconds > 0"
            ),
        )
    elif scheme == "replay":
        path = urllib.parse.unquote(target)
        if not path:
            raise UriError(f"{text!r}: replay: needs a file path, e.g. replay:session.log")
        play_once: int | None = 1
        settings = ReplaySettings(
            path=path,
            speed=opts.get("speed", _positive_float, 1.0, "a number > 0 or inf"),
            loop=opts.get("loop", _loop, play_once, "a count >= 1 or forever"),
            rate_bytes_per_s=opts.get("rate", _finite_positive_float, 480.0, "bytes/s > 0"),
            chunk_bytes=opts.get("chunk", _int_in(1, 1 << 20), 256, "1..1048576"),
            nav_path=opts.get("nav", _non_empty, None, "a navigation file path"),
        )
    else:
        if target:
            raise UriError(f"{text!r}: sim: takes only options, e.g. sim:?seed=1")
        settings = SimSettings(
            seed=opts.get("seed", lambda raw: int(raw, 10), 1, "an integer"),
            motion=opts.get(
                "motion", _choice(SIM_MOTIONS), "static", "one of " + ", ".join(SIM_MOTIONS)
            ),
            speed=opts.get("speed", _positive_float, 1.0, "a number > 0 or inf"),
        )
    return DeviceUri(scheme=scheme, text=text, settings=settings)
