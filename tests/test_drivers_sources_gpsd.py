"""The upstream-gpsd source: TPV/GST/SKY -> Epoch, and against a REAL gpsd fed through a pty."""

from __future__ import annotations

import calendar
import contextlib
import json
import os
import select
import shutil
import socket
import subprocess
import threading
import time
import tty
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from conftest import free_port, require_program

from markovgps.drivers.epoch import Epoch, FixMode, FixStatus
from markovgps.drivers.sources import Backoff, open_source
from markovgps.drivers.sources.gpsd_upstream import GpsdSource, parse_gpsd_time, tpv_to_epoch

DEADLINE_S = 20.0


def test_tpv_members_map_to_epoch_fields() -> None:
    tpv = {
        "class": "TPV",
        "mode": 3,
        "time": "2020-03-18T13:28:19.700Z",
        "lat": 41.574965907,
        "lon": -93.750571904,
        "altHAE": 246.719,
        "altMSL": 278.161,
        "geoidSep": -31.442,
        "speed": 0.183,
        "track": 139.06,
        "climb": -0.05,
        "velN": 1.0,
        "velE": 2.0,
        "velD": 0.5,
        "epx": 3.92,
        "epy": 1.96,
        "epv": 5.88,
    }
    epoch = tpv_to_epoch(tpv, "gpsd://127.0.0.1:2947")
    assert epoch.time_s == pytest.approx(calendar.timegm((2020, 3, 18, 13, 28, 19)) + 0.7)
    assert epoch.mode is FixMode.FIX_3D
    assert epoch.status is FixStatus.AUTONOMOUS  # gpsd omits status 1 ("GPS")
    assert (epoch.lat_deg, epoch.lon_deg) == (41.574965907, -93.750571904)
    assert (epoch.alt_hae_m, epoch.alt_msl_m, epoch.geoid_sep_m) == (246.719, 278.161, -31.442)
    assert (epoch.speed_mps, epoch.track_deg, epoch.climb_mps) == (0.183, 139.06, -0.05)
    assert epoch.vel_enu_mps == (2.0, 1.0, -0.5)
    assert epoch.sigmas is not None  # ep* are ~95 % bounds: 1.96 sigma
    assert (epoch.sigmas.lon_m, epoch.sigmas.lat_m, epoch.sigmas.alt_m) == pytest.approx(
        (2.0, 1.0, 3.0)
    )
    assert epoch.protocol == "gpsd" and epoch.device == "gpsd://127.0.0.1:2947"


def test_gst_and_sky_of_the_same_time_are_merged() -> None:
    t = "2019-04-12T00:39:56.000Z"
    tpv = {"class": "TPV", "mode": 2, "status": 2, "time": t, "lat": -45.8, "lon": 170.5, "epx": 9}
    gst = {"class": "GST", "time": t, "rms": 1.5, "major": 3.0, "minor": 2.0, "orient": 10.0,
           "lat": 2.5, "lon": 2.1, "alt": 4.2}  # fmt: skip
    sky = {"class": "SKY", "time": t, "hdop": 0.93, "pdop": 1.59, "vdop": 1.29,
           "satellites": [{"PRN": 1, "used": True}, {"PRN": 2, "used": False},
                          {"PRN": 3, "used": True}]}  # fmt: skip
    epoch = tpv_to_epoch(tpv, "x", gst, sky)
    assert epoch.status is FixStatus.DGPS and epoch.mode is FixMode.FIX_2D
    assert epoch.sigmas is not None
    assert (epoch.sigmas.rms_m, epoch.sigmas.lat_m, epoch.sigmas.alt_m) == (1.5, 2.5, 4.2)
    assert epoch.dops is not None and (epoch.dops.hdop, epoch.dops.vdop) == (0.93, 1.29)
    assert epoch.satellites_used == 2
    stale = dict(gst, time="2019-04-12T00:39:55.000Z")
    assert tpv_to_epoch(tpv, "x", stale).sigmas.rms_m is None  # type: ignore[union-attr]
    assert tpv_to_epoch({"class": "TPV", "mode": 1}, "x").status is FixStatus.UNKNOWN
    assert tpv_to_epoch({"class": "TPV", "mode": "3"}, "x").mode is FixMode.UNKNOWN
    assert parse_gpsd_time("garbage") is None and parse_gpsd_time(None) is None


@contextlib.contextmanager
def real_gpsd(tmp_path: Path) -> Iterator[tuple[int, int]]:
    """A private gpsd reading a pty (read-only, -b); yields (port, pty master fd)."""
    gpsd = require_program(shutil.which("gpsd") or "/usr/sbin/gpsd")
    master, slave = os.openpty()
    tty.setraw(slave)
    port = free_port()
    env = dict(os.environ, GPSD_SHM_KEY=hex(0x47700000 + port))
    proc = subprocess.Popen(
        [gpsd, "-N", "-n", "-b", "-D", "2", "-S", str(port), "-F", str(tmp_path / "gpsd.sock"),
         os.ttyname(slave)],
        env=env, stdout=subprocess.DEVNULL, stderr=(tmp_path / "gpsd.err").open("wb"),
    )  # fmt: skip
    try:
        end_s = time.monotonic() + DEADLINE_S
        while time.monotonic() < end_s:  # wait until gpsd listens
            with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), 1):
                break
            time.sleep(0.05)
        yield port, master
    finally:
        proc.terminate()
        proc.wait(10)
        os.close(master)
        os.close(slave)


def _last_tpv_per_time(chk: Path) -> dict[str, dict[str, Any]]:
    last: dict[str, dict[str, Any]] = {}
    for line in chk.read_text().splitlines():
        if line.startswith('{"class":"TPV"'):
            report = json.loads(line)
            if "time" in report:
                last[report["time"]] = report
    return last


def _epochs_through_gpsd(workdir: Path, body: bytes, last_time: str) -> list[Epoch]:
    """Feed a log's sentences to a private gpsd through a pty; our GpsdSource's epochs."""
    workdir.mkdir()
    with real_gpsd(workdir) as (port, master):
        states: list[bool] = []
        source = open_source(
            f"gpsd://127.0.0.1:{port}",
            on_state=lambda active, _p: states.append(active),
            backoff=Backoff(initial_s=0.05, max_s=0.5),
        )
        assert isinstance(source, GpsdSource)
        stop = threading.Event()

        primed = threading.Event()
        lines = body.splitlines(keepends=True)

        def feed() -> None:
            # gpsd flushes its input while it hunts for the line speed, so repeat the first two
            # sentences until an epoch came through, then send the whole log, one sentence per
            # ms, draining whatever gpsd writes back.
            while not stop.is_set() and not primed.wait(0.05):
                os.write(master, lines[0] + lines[1])
            for line in lines:
                if stop.is_set():
                    return
                os.write(master, line)
                time.sleep(0.001)
                while select.select([master], [], [], 0)[0]:
                    os.read(master, 4096)

        epochs: list[Epoch] = []
        with source:
            writer = threading.Thread(target=feed)
            writer.start()
            end_s = time.monotonic() + DEADLINE_S
            while time.monotonic() < end_s:
                epoch = source.read(0.5)
                if epoch is not None:
                    primed.set()
                    epochs.append(epoch)
                    if epoch.time_s == parse_gpsd_time(last_time):
                        break
            stop.set()
            writer.join()
        assert states[0] is True
    return epochs


def test_epochs_from_a_real_gpsd(tmp_path: Path, gpsd_testdata: Path) -> None:
    log_path = gpsd_testdata / "trimble" / "nmea-rtk.log"
    raw = log_path.read_bytes()
    body = raw[raw.index(b"\n$") + 1 :]
    expected = _last_tpv_per_time(log_path.with_name(log_path.name + ".chk"))
    epochs = _epochs_through_gpsd(tmp_path / "first", body, max(expected))
    if not epochs:
        # once in a CI run a fresh gpsd delivered nothing within the deadline (its log below
        # says what it did); a second gpsd is a fair retry of the external daemon's start-up,
        # and a fault of ours fails both
        first_err = (tmp_path / "first" / "gpsd.err").read_text(errors="replace")[-2000:]
        warnings.warn(
            f"gpsd delivered no epoch; retrying once. gpsd said: {first_err}", stacklevel=1
        )
        epochs = _epochs_through_gpsd(tmp_path / "second", body, max(expected))
    gpsd_err = max(tmp_path.glob("*/gpsd.err")).read_text(errors="replace")[-2000:]
    timed = [e for e in epochs if e.time_s is not None]
    assert len({e.time_s for e in timed}) == len(timed)  # one epoch per receiver time tag
    matched = 0
    for stamp, tpv in expected.items():
        ours = [e for e in timed if e.time_s == parse_gpsd_time(stamp)]
        if not ours:
            continue
        matched += 1
        epoch = ours[0]
        assert epoch.mode == tpv["mode"] and epoch.status == tpv.get("status", 1)
        assert epoch.lat_deg == pytest.approx(tpv["lat"], abs=1e-9)
        assert epoch.lon_deg == pytest.approx(tpv["lon"], abs=1e-9)
        assert epoch.alt_hae_m == pytest.approx(tpv["altHAE"], abs=1e-3)
    stamps = [time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(e.time_s or 0)) for e in timed]
    assert matched >= 0.9 * len(expected), (
        f"{len(epochs)} epochs ({len(timed)} timed: {stamps[:3]} .. {stamps[-3:]}), "
        f"expected {min(expected)} .. {max(expected)}; gpsd said: {gpsd_err}"
    )
