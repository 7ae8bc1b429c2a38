"""The whole daemon as a process: sim and serial receivers, real clients, signals, state.

Each test starts ``markovgps run`` as a subprocess on loopback with its own
configuration file (state in a temporary directory, no Unix socket in /run) and
stops it with SIGTERM, which must end it with status 0 within 2 seconds.
"""

from __future__ import annotations

import contextlib
import json
import os
import pty
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType

from conftest import free_port, require, require_program

from markovgps.daemon.config import load_config, tracker_design
from markovgps.drivers.sources.sim import SimSource
from markovgps.drivers.sources.uri import SimSettings


def _config(tmp: Path, port: int, device: str, extra: str = "") -> Path:
    path = tmp / "markovgps.toml"
    path.write_text(
        f"""
[device]
uri = "{device}"
silence_timeout_s = 2.0
[listen]
tcp = ["127.0.0.1:{port}"]
unix = []
[state]
directory = "{tmp / "state"}"
save_interval_s = 1.0
{extra}
"""
    )
    return path


@contextlib.contextmanager
def daemon(config: Path) -> Iterator[subprocess.Popen[str]]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "markovgps.daemon.commands.cli", "run", "--config", str(config)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(5)


def _stop(proc: subprocess.Popen[str]) -> str:
    t0 = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    status = proc.wait(5)
    elapsed = time.monotonic() - t0
    out = proc.stdout.read() if proc.stdout else ""
    assert status == 0, out
    assert elapsed < 2.0, f"SIGTERM took {elapsed:.2f} s"
    return out


class Client:
    """A raw gpsd-protocol client that collects every object it receives."""

    def __init__(self, port: int, timeout_s: float = 15.0) -> None:
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                self.sock = socket.create_connection(("127.0.0.1", port), 2.0)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)
        self.sock.settimeout(1.0)
        self.sock.sendall(b'?WATCH={"enable":true,"json":true};\n')
        self.objects: list[dict[str, object]] = []
        self._buf = b""

    def until(self, pred, timeout_s: float = 20.0) -> list[dict[str, object]]:  # type: ignore[no-untyped-def]
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if pred(self.objects):
                return self.objects
            try:
                data = self.sock.recv(65536)
            except TimeoutError:
                continue
            if not data:
                break
            self._buf += data
            *lines, self._buf = self._buf.split(b"\r\n")
            self.objects += [json.loads(line) for line in lines if line]
        raise AssertionError(f"condition not met; last objects: {self.objects[-5:]}")

    def close(self) -> None:
        self.sock.close()


def _tpvs(objs: list[dict[str, object]], mode: int = 3) -> list[dict[str, object]]:
    return [o for o in objs if o.get("class") == "TPV" and o.get("mode") == mode]


def test_sim_daemon_serves_gpspipe_and_stops_on_sigterm(tmp_path: Path) -> None:
    gpspipe = require_program("gpspipe")
    port = free_port()
    with daemon(_config(tmp_path, port, "sim:?seed=2&speed=10")) as proc:
        client = Client(port)
        objs = client.until(lambda o: len(_tpvs(o)) >= 5)
        tpv = _tpvs(objs)[-1]
        assert tpv["status"] == 8  # simulated: no client can take it for a live fix
        assert {"epx", "epy", "epv", "eph"} <= set(tpv)
        assert any(o.get("class") == "MARKOVGPS" and "trueLat" in o for o in objs)
        assert any(o.get("class") == "GST" for o in objs)
        out = subprocess.run(
            [gpspipe, "-w", "-n", "12", f"127.0.0.1:{port}"],
            capture_output=True,
            text=True,
            timeout=30,
            check=True,
        ).stdout
        lines = [json.loads(x) for x in out.splitlines() if x.startswith("{")]
        assert any(o["class"] == "TPV" and o.get("mode") == 3 for o in lines)
        client.close()
        time.sleep(1.5)  # one save interval
        _stop(proc)
    state = json.loads((tmp_path / "state" / "filter-state.json").read_text())
    # the tracker's state: per axis [x, v, a] + the slow error [u, u'] + the fast one [g]
    # (core/tracker.py), as the configuration the daemon ran designs it
    n = tracker_design(load_config(tmp_path / "markovgps.toml")).n_states
    assert n == 3 * (3 + 2 + 1)
    assert state["version"] == 1 and len(state["x"]) == n == len(state["P"])


def test_bad_configuration_exits_78_naming_file_and_key(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('[filter]\ngate_probability = 2.0\n[motion]\nmodle = "static"\n')
    res = subprocess.run(
        [sys.executable, "-m", "markovgps.daemon.commands.cli", "run", "--config", str(bad)],
        capture_output=True,
        text=True,
        timeout=30,
        check=False,
    )
    assert res.returncode == 78
    assert str(bad) in res.stderr and "filter.gate_probability" in res.stderr
    assert "motion.modle" in res.stderr and "model" in res.stderr


def test_sighup_keeps_running_on_a_bad_file_and_applies_a_good_one(tmp_path: Path) -> None:
    port = free_port()
    config = _config(tmp_path, port, "sim:?seed=3&speed=10")
    with daemon(config) as proc:
        client = Client(port)
        client.until(lambda o: len(_tpvs(o)) >= 2)
        good = config.read_text()
        config.write_text(good + "\n[filter]\ngate_probability = -1\n")
        proc.send_signal(signal.SIGHUP)
        time.sleep(1.5)  # the reload reads the file now, before it changes again
        n = len(_tpvs(client.objects))
        client.until(lambda o: len(_tpvs(o)) >= n + 3)  # still serving
        config.write_text(good.replace("silence_timeout_s = 2.0", "silence_timeout_s = 3.0"))
        proc.send_signal(signal.SIGHUP)
        time.sleep(1.5)
        n = len(_tpvs(client.objects))
        client.until(lambda o: len(_tpvs(o)) >= n + 3)
        client.close()
        out = _stop(proc)
    assert "reload refused" in out and "configuration reloaded" in out


def _feed(master: int, stop: threading.Event, seed: int) -> None:
    src = SimSource(SimSettings(seed=seed, speed=5.0))
    src.open()
    while not stop.is_set():
        chunk = src.read(0.2)
        if chunk is None:
            continue
        try:
            os.write(master, chunk.data)
        except OSError:
            return


def test_unplugged_serial_receiver_is_reopened_and_clients_are_told(tmp_path: Path) -> None:
    """Close the pty master (unplug), re-point the link at a new pty (replug)."""
    port = free_port()
    link = tmp_path / "gps0"
    master, slave = pty.openpty()
    link.symlink_to(os.ttyname(slave))
    stop = threading.Event()
    feeder = threading.Thread(target=_feed, args=(master, stop, 4), daemon=True)
    feeder.start()
    try:
        with daemon(_config(tmp_path, port, f"serial:{link}?baud=9600")) as proc:
            client = Client(port)
            client.until(lambda o: len(_tpvs(o)) >= 3)
            stop.set()
            feeder.join(2)
            os.close(master)
            os.close(slave)
            client.until(
                lambda o: (
                    any(x.get("class") == "DEVICE" and x.get("activated") == 0 for x in o)
                    and any(x.get("class") == "TPV" and x.get("mode") == 1 for x in o)
                )
            )
            seen = len(client.objects)
            master, slave = pty.openpty()
            link.unlink()
            link.symlink_to(os.ttyname(slave))
            stop = threading.Event()
            feeder = threading.Thread(target=_feed, args=(master, stop, 5), daemon=True)
            feeder.start()
            client.until(lambda o: len(_tpvs(o[seen:])) >= 3, timeout_s=40.0)
            later = client.objects[seen:]
            assert any(
                x.get("class") == "DEVICE" and isinstance(x.get("activated"), str) for x in later
            )
            client.close()
            _stop(proc)
    finally:
        stop.set()
        for fd in (master, slave):
            with contextlib.suppress(OSError):
                os.close(fd)


def test_watch_client_prints_smoothed_lines(tmp_path: Path) -> None:
    port = free_port()
    with daemon(_config(tmp_path, port, "sim:?seed=6&speed=10")) as proc:
        res = subprocess.run(
            [sys.executable, "-m", "markovgps.daemon.commands.cli", "watch", f"127.0.0.1:{port}",
             "--count", "3"],
            capture_output=True, text=True, timeout=60, check=False,
        )  # fmt: skip
        _stop(proc)
    # the start's fix is withheld until the next confirms it: a "no fix" line, not counted
    lines = [line for line in res.stdout.splitlines() if "no fix" not in line]
    assert res.returncode == 0 and len(lines) == 3, res.stdout
    assert all("true error" in line and "sigma h" in line for line in lines)
    stamp = lines[0].split()[0]
    assert len(stamp) == 24 and stamp.endswith("Z") and stamp[10] == "T"  # ISO-8601, ms


def test_replayed_log_date_header_reaches_the_daemons_decoder(
    tmp_path: Path, gpsd_testdata: Path
) -> None:
    """A Lassen iQ reports a 10-bit GPS week: only the log's "# Date:" places it in 2006."""
    log = gpsd_testdata / "trimble" / "trimble-lassen_iq.log"
    port = free_port()
    with daemon(_config(tmp_path, port, f"replay:{log}?speed=inf&loop=forever")) as proc:
        client = Client(port)
        objs = client.until(lambda o: len([x for x in o if x.get("class") == "TPV"
                                           and "time" in x]) >= 2)  # fmt: skip
        times = [str(x["time"]) for x in objs if x.get("class") == "TPV" and "time" in x]
        assert all(t.startswith("2006-11-2") for t in times), times[:3]
        client.close()
        _stop(proc)


def test_real_gpsd_clients_get_the_daemons_smoothed_fixes(
    tmp_path: Path, gpsd_testdata: Path
) -> None:
    """Python's gps (Debian's python3-gps), gpsdclient and gpsd-client-async against the
    whole daemon. A receiver log without GST, since gpsd-client-async 2.0 rejects any class
    it does not model (GST included); with ?WATCH={"markovgps":false} it gets a plain gpsd
    stream: no MARKOVGPS objects and no GST of the filter's own."""
    import asyncio

    from test_daemon_server_clients import _GPS_MODULE_CLIENT, _import

    log = gpsd_testdata / "nmea" / "bu353s4.log"
    assert b"GST" not in log.read_bytes()
    port = free_port()
    with daemon(_config(tmp_path, port, f"replay:{log}?speed=20&loop=forever")) as proc:
        Client(port).until(lambda o: len(_tpvs(o)) >= 1, timeout_s=30.0)
        python3 = require_program("/usr/bin/python3")
        res = subprocess.run(
            [python3, "-c", _GPS_MODULE_CLIENT, str(port)],
            capture_output=True, text=True, timeout=60, check=False,
        )  # fmt: skip
        require(res.returncode == 0 or "No module named" not in res.stderr, "python3-gps")
        assert res.returncode == 0, res.stderr
        out = json.loads(res.stdout)
        assert all(mode >= 2 for mode, _, _ in out["fixes"]) and "MARKOVGPS" in out["classes"]

        gpsdclient = _import("gpsdclient")
        with gpsdclient.GPSDClient(host="127.0.0.1", port=port, timeout=10) as client:
            tpvs = []
            for report in client.dict_stream(convert_datetime=True):
                if report["class"] == "TPV" and report.get("mode", 0) >= 2:
                    tpvs.append(report)
                if len(tpvs) == 3:
                    break
        assert all(t["status"] == 8 and "eph" in t for t in tpvs)

        agpsd = _import("gpsd_client_async")
        messages = _import("gpsd_client_async.messages")

        async def read() -> list[object]:
            watch = messages.Watch(markovgps=False)
            async with agpsd.GpsdClient("127.0.0.1", port, watch_config=watch) as client:
                fixes: list[object] = []
                async for report in client:
                    if isinstance(report, messages.TPV) and report.mode >= 2:
                        fixes.append(report)
                    if len(fixes) == 3:
                        break
                return fixes

        assert len(asyncio.run(asyncio.wait_for(read(), 30.0))) == 3
        _stop(proc)


def _import_asyncio_gpsd_client() -> tuple[ModuleType, ModuleType]:
    """asyncio-gpsd-client 0.2.2 and its schemas, its pydantic-1 models run by pydantic 2's
    own v1 implementation (``pydantic.v1``): the package pins pydantic < 2 while
    gpsd-client-async needs 2, so it is installed without its dependencies (Makefile)."""
    from test_daemon_server_clients import _import

    v1 = _import("pydantic.v1")
    saved = sys.modules.get("pydantic")
    sys.modules["pydantic"] = v1
    try:
        client = _import("asyncio_gpsd_client")
        schemas = _import("asyncio_gpsd_client.schemas")
    finally:
        if saved is not None:
            sys.modules["pydantic"] = saved
    return client, schemas


def test_strict_and_polling_clients_get_the_daemons_fixes(
    tmp_path: Path, gpsd_testdata: Path
) -> None:
    """asyncio-gpsd-client validates every object against pydantic models of gpsd's schema
    (every DEVICE member, every TPV member of a 3-D fix: magvar, eps, epc, sep, ...);
    gps3 sends its WATCH without a terminator; gpsd-py3 polls with ?POLL."""
    import asyncio

    from test_daemon_server_clients import _import

    agpsd, schemas = _import_asyncio_gpsd_client()
    gps3 = _import("gps3.gps3")
    gpsd_py3 = _import("gpsd")
    port = free_port()
    with daemon(_config(tmp_path, port, "sim:?seed=7&speed=10")) as proc:
        Client(port).until(lambda o: len(_tpvs(o)) >= 1, timeout_s=30.0)

        async def strict() -> list[tuple[int, float, float]]:
            watch = schemas.Watch(markovgps=False)  # no MARKOVGPS, no GST of the filter's
            async with agpsd.GpsdClient("127.0.0.1", port, watch_config=watch) as client:
                assert client.devices.devices[0].bps == 4800  # gpsfake's pty, as gpsd
                fixes = []
                async for tpv in client:
                    fixes.append((int(tpv.mode), tpv.lat, tpv.lon))
                    if len(fixes) == 3:
                        return fixes
            return []

        fixes = asyncio.run(asyncio.wait_for(strict(), 30.0))
        assert [mode for mode, _, _ in fixes] == [3, 3, 3]

        sock, stream = gps3.GPSDSocket(), gps3.DataStream()
        sock.connect(host="127.0.0.1", port=port)
        sock.watch()
        modes = []
        deadline = time.monotonic() + 30.0
        while len(modes) < 3 and time.monotonic() < deadline:
            line = sock.next(timeout=1.0)
            if line and line.startswith('{"class":"TPV"'):
                stream.unpack(line)
                modes.append(stream.TPV["mode"])
        sock.close()
        assert modes == [3, 3, 3]

        _stop(proc)

    # gpsd-py3 reads the last SKY of the POLL, so it needs a receiver with satellites (GSV)
    log = gpsd_testdata / "nmea" / "bu353s4.log"
    with daemon(_config(tmp_path, port, f"replay:{log}?speed=20&loop=forever")) as proc:
        Client(port).until(lambda o: any(x.get("class") == "SKY" for x in o), timeout_s=30.0)
        gpsd_py3.connect(host="127.0.0.1", port=port)
        try:
            packet = gpsd_py3.get_current()
        finally:
            gpsd_py3.gpsd_socket.close()
        assert packet.mode >= 2 and packet.error["x"] > 0  # epx from the filter
        assert packet.sats > 0
        assert gpsd_py3.device()["speed"] == 4800
        _stop(proc)


def test_the_plain_nmea_listener_serves_speed_and_course_of_the_smoothed_fix(
    tmp_path: Path,
) -> None:
    """Issue 11: through the whole daemon (not a hand-made epoch), every smoothed RMC on the
    plain-NMEA listener carries the filter's speed (knots) and course (they were empty)."""
    port, nmea_port = free_port(), free_port()
    config = _config(
        tmp_path,
        port,
        "sim:?seed=4&motion=drive&speed=20",
        extra='[motion]\nmodel = "vehicle"\n',
    )
    text = config.read_text().replace(
        "unix = []", f'unix = []\nnmea_tcp = ["127.0.0.1:{nmea_port}"]'
    )
    config.write_text(text)
    with daemon(config) as proc:
        deadline = time.monotonic() + 20.0
        while True:
            try:
                sock = socket.create_connection(("127.0.0.1", nmea_port), 2.0)
                break
            except OSError:
                assert time.monotonic() < deadline, "the NMEA listener did not come up"
                time.sleep(0.1)
        sock.settimeout(1.0)
        rmcs: list[list[str]] = []
        buf = b""
        while len(rmcs) < 20 and time.monotonic() < deadline + 20.0:
            try:
                data = sock.recv(65536)
            except TimeoutError:
                continue
            if not data:
                break
            buf += data
            *lines, buf = buf.split(b"\r\n")
            for line in lines:
                fields = line.decode("ascii").split("*")[0].split(",")
                if fields[0].endswith("RMC") and fields[2] == "A":
                    rmcs.append(fields)
        sock.close()
        _stop(proc)
    assert len(rmcs) >= 20
    assert all(f[7] and f[8] for f in rmcs)  # speed (knots) and course, every one
    assert all(float(f[7]) >= 0.0 and 0.0 <= float(f[8]) < 360.0 for f in rmcs)
