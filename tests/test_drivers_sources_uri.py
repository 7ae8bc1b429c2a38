"""Device URI parsing: every scheme, its defaults, and clear errors for bad URIs."""

from __future__ import annotations

import math

import pytest

from markovgps.core.errors import UriError
from markovgps.drivers.sources import BACKENDS, ReconnectingSource, open_source, parse
from markovgps.drivers.sources.gpsd_upstream import GpsdSource
from markovgps.drivers.sources.replay import ReplaySource
from markovgps.drivers.sources.uri import (
    SCHEMES,
    GpsdSettings,
    LineSettings,
    ReplaySettings,
    SerialSettings,
    SimSettings,
    TcpSettings,
    UsbSettings,
)


def test_serial_defaults_and_options() -> None:
    assert parse("serial:/dev/ttyUSB0").settings == SerialSettings("/dev/ttyUSB0")
    s = parse("serial:/dev/ttyS0?baud=38400&parity=O&stopbits=2&bytesize=7&rtscts=1&exclusive=0")
    assert s.settings == SerialSettings(
        "/dev/ttyS0", LineSettings(38400, "O", 2.0, 7), rtscts=True, exclusive=False
    )
    assert parse("serial:/dev/x?stopbits=1.5").settings.line.stopbits == 1.5  # type: ignore[union-attr]
    by_id = "serial:/dev/serial/by-id/usb-FTDI_USB__-__Serial_Cable_FT1-if00-port0"
    assert parse(by_id).settings.path.endswith("FT1-if00-port0")  # type: ignore[union-attr]
    assert parse("serial:/tmp/a%3Fb").settings.path == "/tmp/a?b"  # type: ignore[union-attr]


def test_usb_ids_and_serial_forms() -> None:
    assert parse("usb:099e:0121").settings == UsbSettings(0x099E, 0x0121)
    a = parse("usb:099e:0121:FT123?baud=4800").settings
    b = parse("usb:099E:0121?serial=FT123&baud=4800").settings
    assert a == b == UsbSettings(0x099E, 0x0121, "FT123", LineSettings(baud=4800))
    with pytest.raises(UriError, match="two different serial"):
        parse("usb:099e:0121:A?serial=B")
    with pytest.raises(UriError, match="hex"):
        parse("usb:trimble:0121")
    with pytest.raises(UriError, match="VID:PID"):
        parse("usb:099e")


def test_network_schemes() -> None:
    assert parse("tcp://127.0.0.1:5017").settings == TcpSettings("127.0.0.1", 5017)
    assert parse("tcp://[::1]:5018?connect_timeout=1.5").settings == TcpSettings("::1", 5018, 1.5)
    assert parse("gpsd:").settings == GpsdSettings()
    assert parse("gpsd://").settings == GpsdSettings()
    assert parse("gpsd://10.0.0.2").settings == GpsdSettings("10.0.0.2", 2947)
    assert parse("gpsd://127.0.0.1:3000?device=/dev/ttyUSB0").settings == GpsdSettings(
        "127.0.0.1", 3000, "/dev/ttyUSB0"
    )
    for bad in ("tcp://host", "tcp://host:99999", "tcp:host:1", "tcp://:5017"):
        with pytest.raises(UriError):
            parse(bad)


def test_replay_and_sim() -> None:
    assert parse("replay:logs/a.log").settings == ReplaySettings("logs/a.log")
    s = parse("replay:/x.rec?speed=inf&loop=forever&rate=960&chunk=64").settings
    assert isinstance(s, ReplaySettings)
    assert math.isinf(s.speed) and s.loop is None
    assert (s.rate_bytes_per_s, s.chunk_bytes) == (960.0, 64)
    assert parse("replay:x?loop=3&speed=0.5").settings == ReplaySettings("x", 0.5, 3)
    assert parse("sim:").settings == SimSettings()
    assert parse("sim:?seed=7&motion=drive").settings == SimSettings(7, "drive")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("bogus:/dev/x", "valid schemes: serial:, usb:, tcp:, gpsd:, replay:, sim:"),
        ("/dev/ttyUSB0", "unknown device URI scheme"),
        ("serial:/dev/x?speed=9600", "valid options: baud, parity, stopbits, bytesize"),
        ("serial:/dev/x?baud=fast", "bad value 'fast' for option 'baud'"),
        ("serial:/dev/x?baud=0", "positive integer"),
        ("serial:/dev/x?parity=X", "one of N, E, O, M, S"),
        ("serial:/dev/x?stopbits=3", "1, 1.5 or 2"),
        ("serial:/dev/x?bytesize=9", "bytesize"),
        ("serial:/dev/x?baud=1&baud=2", "given twice"),
        ("serial:/dev/x?baud", "not key=value"),
        ("serial:", "needs a device path"),
        ("usb:099e:0121?bytesize=5", "bytesize"),
        ("replay:x?speed=0", "a number > 0 or inf"),
        ("replay:x?speed=nan", "a number > 0 or inf"),
        ("replay:x?loop=0", "forever"),
        ("replay:x?rate=inf", "bytes/s"),
        ("replay:", "needs a file path"),
        ("sim:?motion=fly", "static, walk, drive"),
        ("sim:/x", "only options"),
        ("gpsd://h:1?watch=1", "valid options: device, connect_timeout"),
        ("tcp://h:1?device=x", "valid options: connect_timeout"),
    ],
)
def test_bad_uris_say_why(text: str, message: str) -> None:
    with pytest.raises(UriError) as info:
        parse(text)
    assert message in str(info.value)


def test_open_source_builds_the_right_source() -> None:
    assert isinstance(open_source("serial:/dev/ttyUSB0"), ReconnectingSource)
    assert isinstance(open_source("usb:099e:0121"), ReconnectingSource)
    assert isinstance(open_source("tcp://127.0.0.1:1"), ReconnectingSource)
    assert isinstance(open_source("gpsd://127.0.0.1:1"), GpsdSource)
    replay = open_source("replay:some.log")
    assert isinstance(replay, ReplaySource)
    assert not replay.live
    assert open_source("serial:/dev/ttyUSB0").path == "/dev/ttyUSB0"
    with pytest.raises(UriError):
        open_source("nope:")


def test_every_scheme_has_a_source_and_the_simulator_is_not_live() -> None:
    assert set(BACKENDS) == set(SCHEMES)
    assert not open_source("sim:?seed=1").live
