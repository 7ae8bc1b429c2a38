"""Our plain-NMEA listener as a receiver for a real gpsd: gpsd reads our smoothed GGA/RMC/GST.

A server thread serves :func:`markovgps.daemon.service.nmea_fix.fix_sentences` on a loopback
port every 0.2 s; gpsd is started on ``tcp://`` that port, and its TPV and GST must carry our
position and our 1-sigma figures.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from conftest import PublishingServer, free_port, require

from markovgps.daemon.service.gpsd_json import FixUncertainty
from markovgps.daemon.service.nmea_fix import fix_sentences
from markovgps.daemon.service.server import GpsdServer
from markovgps.drivers.epoch import Dops, Epoch, FixMode

LAT_DEG, LON_DEG, ALT_MSL_M = -33.8567844, 151.2152967, 42.125
UNCERTAINTY = FixUncertainty(sigma_e_m=0.7, sigma_n_m=1.2, sigma_u_m=2.5, cov_en_m2=0.1)


class NmeaFeeder(PublishingServer):
    """Plain-NMEA listener in a background thread, publishing one fix every 0.2 s."""

    period_s = 0.2

    async def start(self, server: GpsdServer) -> None:  # type: ignore[override]
        self.port = await server.listen_nmea_tcp("127.0.0.1", 0)

    def publish(self, server: GpsdServer) -> None:  # type: ignore[override]
        epoch = Epoch(device="smoothed", time_s=round(time.time(), 1), mode=FixMode.FIX_3D,
                      lat_deg=LAT_DEG, lon_deg=LON_DEG, alt_msl_m=ALT_MSL_M, geoid_sep_m=22.0,
                      speed_mps=0.0, track_deg=0.0, satellites_used=9,
                      dops=Dops(hdop=0.8))  # fmt: skip
        server.publish_smoothed_nmea(fix_sentences(epoch, UNCERTAINTY))


@pytest.fixture
def gpsd_on_our_nmea(tmp_path_factory: pytest.TempPathFactory) -> Iterator[int]:
    search = os.pathsep.join([os.environ.get("PATH", ""), "/usr/sbin", "/sbin"])
    gpsd = shutil.which("gpsd", path=search)
    require(gpsd is not None, "gpsd is not installed (Debian package gpsd)")
    assert gpsd is not None
    control = Path(tmp_path_factory.mktemp("g")) / "gpsd.sock"
    with NmeaFeeder() as feeder:
        port = free_port()
        proc = subprocess.Popen(
            [gpsd, "-N", "-n", "-S", str(port), "-F", str(control),
             f"tcp://127.0.0.1:{feeder.port}"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        try:
            yield port
        finally:
            proc.terminate()
            proc.wait(10)


def _gpsd_reports(
    port: int, deadline_s: float = 20.0
) -> tuple[dict[str, object], dict[str, object]]:
    end = time.monotonic() + deadline_s
    while True:
        try:
            conn = socket.create_connection(("127.0.0.1", port), timeout=5.0)
            break
        except OSError:
            if time.monotonic() > end:
                raise
            time.sleep(0.05)
    tpv: dict[str, object] | None = None
    gst: dict[str, object] | None = None
    with conn, conn.makefile("rb") as lines:
        conn.sendall(b'?WATCH={"enable":true,"json":true}\n')
        for raw in lines:
            obj = json.loads(raw)
            if obj["class"] == "TPV" and obj.get("mode") == 3 and "altMSL" in obj:
                tpv = obj
            elif obj["class"] == "GST" and "lat" in obj:
                gst = obj
            if (tpv and gst) or time.monotonic() > end:
                break
    assert tpv is not None and gst is not None, "gpsd reported no 3D fix and GST"
    return tpv, gst


def test_gpsd_reads_our_smoothed_nmea(gpsd_on_our_nmea: int) -> None:
    tpv, gst = _gpsd_reports(gpsd_on_our_nmea)
    assert tpv["lat"] == pytest.approx(LAT_DEG, abs=1e-9)
    assert tpv["lon"] == pytest.approx(LON_DEG, abs=1e-9)
    assert tpv["altMSL"] == pytest.approx(ALT_MSL_M, abs=1e-3)
    assert (gst["lat"], gst["lon"], gst["alt"]) == (1.2, 0.7, 2.5)
    major, minor = UNCERTAINTY.horizontal_principal_variances_m2()
    assert gst["major"] == pytest.approx(major**0.5, abs=1e-3)
    assert gst["minor"] == pytest.approx(minor**0.5, abs=1e-3)
