"""Real gpsd clients against our server: gpspipe, cgps, Python's gps, gpsdclient, gpsd-client-async,
gps3, gpsd-py3 and asyncio-gpsd-client.

The server runs in a thread with its own event loop and publishes, every 0.1 s, one NMEA
sentence, a TPV, a MARKOVGPS extension object, a GST and a SKY, the way the pipeline will.
Each client must get our TPVs while the unknown MARKOVGPS class goes past it.
"""

from __future__ import annotations

import asyncio
import importlib
import json
import subprocess
import time
from collections.abc import Iterator
from types import ModuleType

import pytest
from conftest import PublishingServer, require, require_program

from markovgps.daemon.service import gpsd_json
from markovgps.daemon.service.gpsd_json import FilterReport
from markovgps.daemon.service.server import GpsdServer
from markovgps.drivers.epoch import Dops, Epoch, FixMode
from markovgps.drivers.sky import Satellite, Sky

DEVICE = "/dev/ttyUSB0"
LAT_DEG, LON_DEG = 45.123456789, 7.654321
GGA = b"$GPGGA,131519.00,4507.40741,N,00739.25926,E,1,08,0.95,218.1,M,47.0,M,,*6E\r\n"


class FeedingServer(PublishingServer):
    """A GpsdServer on 127.0.0.1 in a background thread, publishing a fix every 0.1 s."""

    def __init__(self, *, with_gst: bool = True) -> None:
        super().__init__()
        self.with_gst = with_gst

    async def start(self, server: GpsdServer) -> None:  # type: ignore[override]
        self.port = await server.listen_tcp("127.0.0.1", 0)
        server.device_changed(
            gpsd_json.device_object(DEVICE, driver="NMEA0183", activated_s=time.time(),
                                    native=0, bps=9600, parity="N", cycle_s=1.0),
            activated=True,
        )  # fmt: skip

    def publish(self, server: GpsdServer) -> None:  # type: ignore[override]
        now = time.time()
        epoch = Epoch(device=DEVICE, time_s=now, mode=FixMode.FIX_3D, lat_deg=LAT_DEG,
                      lon_deg=LON_DEG, alt_hae_m=265.1, alt_msl_m=218.1, speed_mps=0.5,
                      track_deg=90.0, satellites_used=8,
                      dops=Dops(hdop=0.95, vdop=1.3, pdop=1.6))  # fmt: skip
        server.publish_nmea(GGA, DEVICE)
        server.publish_tpv(gpsd_json.tpv_object(epoch))
        report = FilterReport(error_enu_m=(0.1, 0.2, 0.3), nis=1.1, epochs=self.published)
        server.publish_extension(gpsd_json.markovgps_object(report, raw=epoch))
        if self.with_gst:
            server.publish_gst(gpsd_json.gst_from_uncertainty(
                gpsd_json.FixUncertainty(sigma_e_m=1.0, sigma_n_m=1.5, sigma_u_m=2.0),
                device=DEVICE, time_s=now))  # fmt: skip
        sats = tuple(Satellite("GP", p, 5.0 * p, 30.0 * p, 40.0, p < 10) for p in range(2, 14))
        sky = gpsd_json.sky_object(Sky(DEVICE, now, sats, epoch.dops))
        assert sky is not None
        server.publish_sky(sky)


@pytest.fixture
def feeding_server() -> Iterator[FeedingServer]:
    with FeedingServer() as server:
        yield server


def _import(name: str) -> ModuleType:
    """The module ``name``; skips (fails under CI) when it is not installed."""
    try:
        return importlib.import_module(name)
    except ImportError:
        require(False, f"Python package {name} is not installed")
        raise


def _run(cmd: list[str], timeout_s: float = 20.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, check=False)


def test_gpspipe_json_gets_tpvs_and_the_extension(feeding_server: FeedingServer) -> None:
    gpspipe = require_program("gpspipe")
    result = _run([gpspipe, "-w", "-n", "20", f"127.0.0.1:{feeding_server.port}"])
    assert result.returncode == 0, result.stderr
    objects = [json.loads(line) for line in result.stdout.splitlines() if line.startswith("{")]
    classes = [o["class"] for o in objects]
    assert classes[:3] == ["VERSION", "DEVICES", "WATCH"]
    tpvs = [o for o in objects if o["class"] == "TPV"]
    assert tpvs and all(t["lat"] == LAT_DEG and t["lon"] == LON_DEG for t in tpvs)
    assert "MARKOVGPS" in classes


def test_gpspipe_raw_gets_the_nmea_byte_for_byte(feeding_server: FeedingServer) -> None:
    gpspipe = require_program("gpspipe")
    result = _run([gpspipe, "-r", "-n", "8", f"127.0.0.1:{feeding_server.port}"])
    assert result.returncode == 0, result.stderr
    assert GGA.decode().rstrip("\r\n") in result.stdout.splitlines()


_GPS_MODULE_CLIENT = """
import json, sys
import gps
session = gps.gps(host="127.0.0.1", port=sys.argv[1], mode=gps.WATCH_ENABLE | gps.WATCH_JSON)
classes, fixes = [], []
while len(fixes) < 5:
    report = session.next()
    classes.append(report["class"])
    if report["class"] == "TPV":
        fixes.append([session.fix.mode, session.fix.latitude, session.fix.longitude])
print(json.dumps({"classes": classes, "fixes": fixes}))
"""


def test_python_gps_module_reads_fixes(feeding_server: FeedingServer) -> None:
    python3 = "/usr/bin/python3"
    probe = _run([python3, "-c", "import gps"]) if require_program(python3) else None
    require(probe is not None and probe.returncode == 0, "python3-gps is not installed")
    result = _run([python3, "-c", _GPS_MODULE_CLIENT, str(feeding_server.port)])
    assert result.returncode == 0, result.stderr
    out = json.loads(result.stdout)
    assert out["fixes"] == [[3, LAT_DEG, LON_DEG]] * 5
    assert "MARKOVGPS" in out["classes"]


def test_gpsdclient_reads_fixes(feeding_server: FeedingServer) -> None:
    gpsdclient = _import("gpsdclient")
    classes: list[str] = []
    fixes = []
    with gpsdclient.GPSDClient(host="127.0.0.1", port=feeding_server.port, timeout=10) as client:
        for report in client.dict_stream(convert_datetime=True):
            classes.append(report["class"])
            if report["class"] == "TPV":
                fixes.append((report["mode"], report["lat"], report["lon"], report["time"].year))
            if len(fixes) == 5:
                break
    assert fixes == [(3, LAT_DEG, LON_DEG, time.gmtime().tm_year)] * 5
    assert "MARKOVGPS" in classes


def test_gpsd_client_async_reads_fixes_with_the_extension_off() -> None:
    agpsd = _import("gpsd_client_async")
    messages = _import("gpsd_client_async.messages")

    async def read(port: int) -> list[object]:
        watch = messages.Watch(markovgps=False)  # extra member, ignored by gpsd
        async with agpsd.GpsdClient("127.0.0.1", port, watch_config=watch) as client:
            assert client.devices.devices[0].path == DEVICE
            fixes = []
            async for report in client:
                if isinstance(report, messages.TPV):
                    fixes.append((report.mode, report.lat, report.lon))
                if len(fixes) == 5:
                    return fixes
        return fixes

    # gpsd-client-async 2.0 models only SKY/TPV/DEVICE(S)/VERSION/WATCH/POLL and raises on
    # any other class, GST included (a real gpsd would break it the same way).
    with FeedingServer(with_gst=False) as server:
        fixes = asyncio.run(asyncio.wait_for(read(server.port), 20.0))
    assert fixes == [(3, LAT_DEG, LON_DEG)] * 5


def test_gpsd_client_async_rejects_unknown_classes() -> None:
    # Why the server offers ?WATCH={"markovgps":false}: with the extension on, this client
    # fails on the first MARKOVGPS object.
    agpsd = _import("gpsd_client_async")
    pydantic = _import("pydantic")

    async def read(port: int) -> None:
        async with agpsd.GpsdClient("127.0.0.1", port) as client:
            for _ in range(20):
                await client.__anext__()

    with FeedingServer(with_gst=False) as server, pytest.raises(pydantic.ValidationError):
        asyncio.run(asyncio.wait_for(read(server.port), 20.0))


def test_gps3_reads_fixes(feeding_server: FeedingServer) -> None:
    # gps3 sends ?WATCH={"enable":true,"json":true} with no ";" and no newline
    gps3 = _import("gps3.gps3")
    socket, stream = gps3.GPSDSocket(), gps3.DataStream()
    socket.connect(host="127.0.0.1", port=feeding_server.port)
    socket.watch()
    classes: list[str] = []
    fixes = []
    deadline = time.monotonic() + 20.0

    def read_until(cls: str, count: int) -> list[str]:
        lines: list[str] = []
        while sum(1 for c in classes if c == cls) < count and time.monotonic() < deadline:
            line = socket.next(timeout=1.0)
            if line:
                lines.append(line)
                classes.append(json.loads(line)["class"])
                stream.unpack(line)  # skips (and says so on stderr) classes it does not know
                if classes[-1] == "TPV":
                    fixes.append((stream.TPV["mode"], stream.TPV["lat"], stream.TPV["lon"]))
        return lines

    try:
        read_until("TPV", 5)
        socket.send('?WATCH={"enable":false}')  # quiet, then ask for DEVICES alone
        time.sleep(0.3)
        socket.send("?DEVICES;")
        read_until("DEVICES", 1 + classes.count("DEVICES"))
    finally:
        socket.close()
    # each next() reads through a new file object, so lines that arrived together can be
    # lost (with gpsd as with us): the banner comes first, the rest is not certain
    assert classes[0] == "VERSION"
    assert fixes[:5] == [(3, LAT_DEG, LON_DEG)] * 5
    assert stream.DEVICES["devices"][0]["bps"] == 9600


def test_gpsd_py3_polls_fixes(feeding_server: FeedingServer) -> None:
    # gpsd-py3 watches without "json" (nothing streams) and then sends ?POLL; it reads the
    # last TPV and the last SKY of the POLL, and the device's bps from DEVICES.
    gpsd = _import("gpsd")
    gpsd.connect(host="127.0.0.1", port=feeding_server.port)
    deadline = time.monotonic() + 20.0
    fixes = []
    while len(fixes) < 5 and time.monotonic() < deadline:
        time.sleep(0.1)
        try:
            packet = gpsd.get_current()
        except IndexError:  # the POLL holds no SKY yet: the client cannot cope with that
            continue
        fixes.append((packet.mode, *packet.position(), packet.sats, packet.sats_valid))
    gpsd.gpsd_socket.close()
    assert fixes == [(3, LAT_DEG, LON_DEG, 12, 8)] * 5
    assert gpsd.device() == {"path": DEVICE, "speed": 9600, "driver": "NMEA0183"}


def test_cgps_shows_the_fix(feeding_server: FeedingServer) -> None:
    cgps = require_program("cgps")
    tmux = require_program("tmux")
    session = f"markovgps-cgps-{feeding_server.port}"
    subprocess.run([tmux, "new-session", "-d", "-s", session, "-x", "120", "-y", "40",
                    f"{cgps} 127.0.0.1:{feeding_server.port}"], check=True, timeout=10)  # fmt: skip
    try:
        screen = ""
        deadline = time.monotonic() + 15.0
        while time.monotonic() < deadline:
            time.sleep(0.5)
            screen = subprocess.run([tmux, "capture-pane", "-p", "-t", session], check=True,
                                    capture_output=True, text=True, timeout=10).stdout  # fmt: skip
            if "45.12345679 N" in screen and "3D FIX" in screen:
                break
        assert "45.12345679 N" in screen, screen
        assert "7.65432100 E" in screen, screen
        assert "3D FIX" in screen, screen
    finally:
        subprocess.run([tmux, "kill-session", "-t", session], check=False, timeout=10)
