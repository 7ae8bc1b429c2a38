"""The daemon under attack (issue 12): signals, bad files, bad clients, absurd values.

Every test runs ``markovgps run`` (or ``check-config``) as a process, on loopback or a pty,
and checks what a user or systemd would see: exit status, time, log lines, files.
"""

from __future__ import annotations

import json
import os
import pty
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from conftest import free_port
from test_daemon_e2e import Client, _config, _stop, _tpvs, daemon

from markovgps.daemon.config import load_config
from markovgps.daemon.tracking.build import filter_from_config
from markovgps.daemon.tracking.fix_filter import STATE_VERSION
from markovgps.drivers.sources.sim import SIM_SITE, SimSource
from markovgps.drivers.sources.uri import SimSettings

CLI = [sys.executable, "-m", "markovgps.daemon.commands.cli"]


class StallingTcpReceiver:
    """A loopback NMEA receiver: serves simulated fixes to the first connection, then hangs
    up with its accept queue full, so that the daemon's reconnection blocks in ``connect``
    (its SYN goes unanswered) until the connect timeout."""

    def __init__(self, seed: int = 7) -> None:
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(0)
        self.port = int(self.sock.getsockname()[1])
        self.stop = threading.Event()
        self.filler: socket.socket | None = None
        self._seed = seed
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        conn, _ = self.sock.accept()
        src = SimSource(SimSettings(seed=self._seed, speed=10.0))
        src.open()
        with conn:
            while not self.stop.is_set():
                chunk = src.read(0.2)
                if chunk is not None:
                    try:
                        conn.sendall(chunk.data)
                    except OSError:
                        return
            # one connection fills the backlog of listen(0); the daemon's next SYN is dropped
            self.filler = socket.create_connection(("127.0.0.1", self.port), 2.0)

    def hang_up(self) -> None:
        self.stop.set()
        self._thread.join(5.0)

    def close(self) -> None:
        self.stop.set()
        if self.filler is not None:
            self.filler.close()
        self.sock.close()


def test_sigterm_while_the_tcp_receiver_is_reconnecting_exits_0_and_saves_state(
    tmp_path: Path,
) -> None:
    """Item 1: the reader thread is stuck in connect(); SIGTERM abandons it, exits 0 within
    2 s, saves the filter state and closes the recording."""
    receiver = StallingTcpReceiver()
    port = free_port()
    state = tmp_path / "state" / "filter-state.json"
    rec_dir = tmp_path / "rec"
    config = _config(
        tmp_path,
        port,
        f"tcp://127.0.0.1:{receiver.port}?connect_timeout=30",
        f'[recording]\nenabled = true\ndirectory = "{rec_dir}"\n',
    )
    config.write_text(config.read_text().replace("save_interval_s = 1.0", "save_interval_s = 600"))
    try:
        with daemon(config) as proc:
            client = Client(port)
            client.until(lambda o: len(_tpvs(o)) >= 3)
            receiver.hang_up()
            client.until(lambda o: any(x.get("class") == "TPV" and x.get("mode") == 1 for x in o))
            time.sleep(1.0)  # the reconnection is under way, blocked in connect()
            assert not state.exists()  # only the shutdown saves it (interval 600 s)
            client.close()
            out = _stop(proc)
    finally:
        receiver.close()
    assert "Traceback" not in out, out
    saved = json.loads(state.read_text())
    assert len(saved["x"]) == filter_from_config(load_config(config)).state_design.n_states
    (recording,) = rec_dir.glob("*.rec")
    replayed = subprocess.run(
        [*CLI, "decode", str(recording)], capture_output=True, text=True, timeout=60, check=True
    )
    assert replayed.stdout.count('"class":"TPV"') >= 3


DEEP = "[" * 3000 + "]" * 3000


@pytest.mark.parametrize("command", ["check-config", "run"])
@pytest.mark.parametrize(
    ("text", "key", "reason"),
    [
        ("[filter.error.east]\nsigma_u_m = 1e160\n", "filter.error.east.sigma_u_m", "<= 1e+06"),
        ("[motion]\nsigma_x_mps = 1e160\n", "motion.sigma_x_mps", "<= 1e+06"),
        ("[motion]\nalpha_per_s = 1e-300\n", "motion.alpha_per_s", "[1e-06, 100]"),
        ("[listen]\nmax_clients = 2147483648\n", "listen.max_clients", "[1, 65535]"),
        (f"deep = {DEEP}\n", "", "nested too deeply"),
        (
            '[frame]\nreference = "fixed"\nlat_deg = 95\nlon_deg = 13\nalt_m = 40\n',
            "frame.lat_deg",
            "[-90, 90]",
        ),
    ],
)
def test_absurd_configuration_is_one_clear_error_and_exit_78(
    tmp_path: Path, command: str, text: str, key: str, reason: str
) -> None:
    """Item 2: each is reported once, naming file, key and reason, by both commands alike."""
    bad = tmp_path / "bad.toml"
    bad.write_text(text + '[device]\nuri = "sim:"\n')
    args = [command, str(bad)] if command == "check-config" else [command, "--config", str(bad)]
    res = subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=60, check=False)
    assert res.returncode == 78, res.stderr
    assert "Traceback" not in res.stderr
    (line,) = [x for x in res.stderr.splitlines() if str(bad) in x]  # one problem, once
    assert reason in line
    assert f"{bad}: {key}:" in line if key else f"{bad}: expected" in line


def test_a_byte_order_mark_is_accepted(tmp_path: Path) -> None:
    """Item 2: a configuration saved by an editor that writes a UTF-8 BOM."""
    path = tmp_path / "bom.toml"
    path.write_bytes(b'\xef\xbb\xbf[device]\nuri = "sim:?seed=9"\n')
    res = subprocess.run(
        [*CLI, "check-config", str(path)], capture_output=True, text=True, timeout=60, check=False
    )
    assert res.returncode == 0, res.stderr
    assert 'uri = "sim:?seed=9"' in res.stdout


def test_the_extreme_valid_error_models_run_without_overflow(tmp_path: Path) -> None:
    """Item 2: the bounds are what the filter can take: the largest sigmas and both ends of
    the rates still give smoothed fixes."""
    port = free_port()
    extra = (
        "[motion]\nalpha_per_s = 100.0\nsigma_x_mps = 1e6\n"
        "[measurement]\nsigma_p_m = [1e6, 1e-3, 1.0]\nsigma_v_mps = [1e6, 1e-3, 1.0]\n"
        "[filter.error.east]\nbeta_per_s = 100.0\nsigma_u_m = 1e6\n"
        "[filter.error.north]\nbeta_per_s = 1e-6\nsigma_u_m = 1e6\n"
        "[filter.error.up]\nbeta_per_s = 1e-6\nsigma_u_m = 0.0\n"
    )
    with daemon(_config(tmp_path, port, "sim:?seed=8&speed=10", extra)) as proc:
        client = Client(port)
        objs = client.until(lambda o: len(_tpvs(o)) >= 5)
        client.close()
        out = _stop(proc)
    assert all("lat" in t and "lon" in t for t in _tpvs(objs)), objs[-3:]
    assert "Traceback" not in out and "Error" not in out, out


def _ask(port: int, request: bytes, cls: str) -> dict[str, object]:
    """The first ``cls`` object a fresh connection gets in reply to ``request``."""
    with socket.create_connection(("127.0.0.1", port), 5.0) as sock:
        sock.sendall(request)
        buf = b""
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            data = sock.recv(65536)
            assert data, f"closed without a {cls}: {buf!r}"
            buf += data
            for line in buf.split(b"\r\n")[:-1]:
                obj = json.loads(line)
                if obj.get("class") == cls:
                    assert isinstance(obj, dict)
                    return obj
    raise AssertionError(f"no {cls} in {buf!r}")


def _devices(port: int) -> list[dict[str, object]]:
    devices = _ask(port, b"?DEVICES;\n", "DEVICES")["devices"]
    assert isinstance(devices, list)
    return devices


def test_sighup_applies_a_reload_whole_or_not_at_all(tmp_path: Path) -> None:
    """Items 3 and 7: a reload that validates but cannot be applied (its recording directory
    cannot be made) changes nothing and says so; a later valid one that changes the device
    takes effect, and the old device leaves DEVICES."""
    port = free_port()
    config = _config(tmp_path, port, "sim:?seed=3&speed=10")
    good = config.read_text()
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    with daemon(config) as proc:
        client = Client(port)
        client.until(lambda o: len(_tpvs(o)) >= 2)
        config.write_text(
            good.replace("seed=3", "seed=4")
            + f'[recording]\nenabled = true\ndirectory = "{blocker / "rec"}"\n'
        )
        proc.send_signal(signal.SIGHUP)
        time.sleep(1.5)
        n = len(client.objects)
        client.until(lambda o: len(_tpvs(o[n:])) >= 3)  # still serving the old device
        assert {t["device"] for t in _tpvs(client.objects[n:])} == {"sim:?seed=3&motion=static"}
        assert [d["path"] for d in _devices(port)] == ["sim:?seed=3&motion=static"]
        config.write_text(good.replace("seed=3", "seed=4"))
        proc.send_signal(signal.SIGHUP)
        client.until(
            lambda o: any(t["device"] == "sim:?seed=4&motion=static" for t in _tpvs(o[n:]))
        )
        (device,) = _devices(port)
        assert device["path"] == "sim:?seed=4&motion=static"
        assert isinstance(device.get("activated"), str)
        client.close()
        out = _stop(proc)
    assert "reload not applied, keeping the running configuration" in out, out
    assert "configuration reloaded" in out and "(device reopened)" in out, out
    assert "Task exception was never retrieved" not in out and "Traceback" not in out, out


def test_a_device_absent_at_start_is_listed_not_activated(tmp_path: Path) -> None:
    """Item 7: a serial device that does not exist yet: DEVICES has it without
    ``activated``, POLL counts no active device."""
    port = free_port()
    missing = tmp_path / "no-such-tty"
    with daemon(_config(tmp_path, port, f"serial:{missing}")) as proc:
        client = Client(port)
        time.sleep(1.0)
        (device,) = _devices(port)
        assert device["path"] == str(missing)
        assert "activated" not in device, device
        assert _ask(port, b'?WATCH={"enable":false};?POLL;\n', "POLL")["active"] == 0
        client.close()
        out = _stop(proc)
    assert "unavailable" in out


def _state(config: Path) -> dict[str, object]:
    """A valid saved state for ``config``'s model at the simulated site, a minute old."""
    design = filter_from_config(load_config(config)).state_design
    n = design.n_states
    return {
        "version": STATE_VERSION,
        "design": repr(design),
        "time_s": time.time() - 60.0,
        "reference": list(SIM_SITE),
        "x": [0.0] * n,
        "P": [[100.0 if i == j else 0.0 for j in range(n)] for i in range(n)],
        "adaptive": None,
    }


def _corrupt(name: str, state: dict[str, object]) -> object:
    x, cov = state["x"], state["P"]
    assert isinstance(x, list) and isinstance(cov, list)
    if name == "nan-in-x":
        x[1] = float("nan")
    elif name == "inf-in-P":
        cov[3][3] = float("inf")
    elif name == "P-not-definite":
        cov[0][0] = -100.0
    elif name == "P-not-symmetric":
        cov[0][1] = 50.0
    elif name == "reference-of-two":
        state["reference"] = list(SIM_SITE)[:2]
    elif name == "empty-list":
        return []
    elif name == "null":
        return None
    return state


@pytest.mark.parametrize(
    ("name", "reason"),
    [
        ("valid", None),
        ("nan-in-x", "x holds a value that is not finite"),
        ("inf-in-P", "P holds a value that is not finite"),
        ("P-not-definite", "P is not positive definite"),
        ("P-not-symmetric", "P is not symmetric"),
        ("reference-of-two", "reference is not a list of 3 numbers"),
        ("empty-list", "not a JSON object (found list)"),
        ("null", "not a JSON object (found NoneType)"),
    ],
)
def test_a_saved_state_is_checked_before_it_is_used(
    tmp_path: Path, name: str, reason: str | None
) -> None:
    """Item 4: a state that parses but cannot be right is not used, and the log says why;
    the fixes are served as without it. A valid one is applied."""
    port = free_port()
    config = _config(tmp_path, port, "sim:?seed=11&speed=10")
    (tmp_path / "state").mkdir()
    state = _corrupt(name, _state(config))
    (tmp_path / "state" / "filter-state.json").write_text(json.dumps(state))
    with daemon(config) as proc:
        client = Client(port)
        objs = client.until(lambda o: len(_tpvs(o)) >= 5)
        client.close()
        out = _stop(proc)
    assert "Traceback" not in out, out
    assert all("lat" in t and "lon" in t and "eph" in t for t in _tpvs(objs)), objs[-3:]
    if reason is None:
        assert "filter-state.json applied" in out, out
    else:
        assert f"filter-state.json not used: {reason}" in out, out
        assert "applied" not in out


def test_a_fifo_at_the_state_path_does_not_block_the_daemon(tmp_path: Path) -> None:
    """Item 4: only a regular file is opened, without blocking."""
    port = free_port()
    (tmp_path / "state").mkdir()
    os.mkfifo(tmp_path / "state" / "filter-state.json")
    with daemon(_config(tmp_path, port, "sim:?seed=12&speed=10")) as proc:
        client = Client(port)
        client.until(lambda o: len(_tpvs(o)) >= 2)
        client.close()
        out = _stop(proc)
    assert "filter-state.json not used: not a regular file (a FIFO)" in out, out


def _listen_config(tmp_path: Path, listen: str) -> Path:
    path = tmp_path / "listen.toml"
    path.write_text(
        f'[device]\nuri = "sim:"\n[state]\ndirectory = "{tmp_path / "state"}"\n[listen]\n{listen}'
    )
    return path


def _run_or_check(command: str, config: Path) -> subprocess.CompletedProcess[str]:
    args = (
        [command, str(config)] if command == "check-config" else [command, "--config", str(config)]
    )
    return subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=30, check=False)


@pytest.mark.parametrize("command", ["run", "check-config"])
@pytest.mark.parametrize("case", ["port-in-use", "missing-directory", "socket-served", "none"])
def test_a_configured_listener_that_cannot_be_created_is_one_line_and_exit_78(
    tmp_path: Path, command: str, case: str
) -> None:
    """Item 5 (and issue 11): one line naming the address and the reason, exit 78, which the
    unit's RestartPreventExitStatus=78 does not restart; check-config says the same."""
    holder: socket.socket | None = None
    if case == "port-in-use":
        holder = socket.create_server(("127.0.0.1", 0))
        address = f"127.0.0.1:{holder.getsockname()[1]}"
        listen, expected = f'tcp = ["{address}"]\nunix = []\n', (address, "Address already in use")
    elif case == "missing-directory":
        path = tmp_path / "no-dir" / "gps.sock"
        listen = f'tcp = []\nunix = ["{path}"]\n'
        expected = (str(path), f"the directory {path.parent} does not exist")
    elif case == "socket-served":
        path = tmp_path / "gps.sock"
        holder = socket.socket(socket.AF_UNIX)
        holder.bind(str(path))
        holder.listen()
        listen, expected = f'tcp = []\nunix = ["{path}"]\n', (str(path), "served by another")
    else:
        listen, expected = "tcp = []\nunix = []\n", ("no listener left", "")
    try:
        res = _run_or_check(command, _listen_config(tmp_path, listen))
    finally:
        if holder is not None:
            holder.close()
    in_use = case in ("port-in-use", "socket-served") and command == "check-config"
    # in use is the machine's state now (the daemon itself, or systemd's socket unit, may hold
    # it): check-config warns that run would exit 78
    assert res.returncode == (0 if in_use else 78), res.stderr
    assert "Traceback" not in res.stderr
    (line,) = [x for x in res.stderr.splitlines() if expected[0] in x]
    assert expected[1] in line
    if in_use:
        assert line.startswith("warning:") and "would exit 78" in line
    if case == "socket-served":
        assert path.exists()  # not taken over


def test_a_default_listener_that_cannot_be_created_is_skipped_with_a_warning(
    tmp_path: Path,
) -> None:
    """Issue 11: the built-in default Unix socket (/run/markovgps, made by systemd) is
    skipped outside systemd with one warning; the named TCP listener serves."""
    if Path("/run/markovgps").exists():
        pytest.skip("/run/markovgps exists here: the default socket can be created")
    port = free_port()
    config = _listen_config(tmp_path, f'tcp = ["127.0.0.1:{port}"]\n')
    check = _run_or_check("check-config", config)
    assert check.returncode == 0, check.stderr
    (warning,) = [x for x in check.stderr.splitlines() if "/run/markovgps/markovgps.sock" in x]
    assert "skipped" in warning and "/run/markovgps does not exist" in warning
    with daemon(config) as proc:
        Client(port).close()
        out = _stop(proc)
    (warning,) = [x for x in out.splitlines() if "/run/markovgps/markovgps.sock" in x]
    assert "WARNING" in warning and "/run/markovgps does not exist" in warning


class _Lines:
    """A raw client reading CRLF-separated JSON objects."""

    def __init__(self, port: int) -> None:
        deadline = time.monotonic() + 15.0
        while True:  # the daemon may still be starting
            try:
                self.sock = socket.create_connection(("127.0.0.1", port), 5.0)
                break
            except ConnectionRefusedError:
                assert time.monotonic() < deadline, "the daemon never listened"
                time.sleep(0.1)
        self.sock.settimeout(5.0)
        self._buf = b""

    def next(self, cls: str) -> dict[str, object]:
        while True:
            while b"\r\n" in self._buf:
                line, self._buf = self._buf.split(b"\r\n", 1)
                obj = json.loads(line)
                if obj.get("class") == cls:
                    assert isinstance(obj, dict)
                    return obj
            data = self.sock.recv(65536)
            assert data, f"connection closed while waiting for {cls}"
            self._buf += data


def test_deeply_nested_requests_get_errors_and_one_log_line_per_10_s(tmp_path: Path) -> None:
    """Item 6: 990 '[' after ?WATCH= (under the line limit) is an ERROR object, the session
    goes on, and 200 of them log one line (plus the count when the client leaves)."""
    port = free_port()
    with daemon(_config(tmp_path, port, "sim:?seed=13&speed=10")) as proc:
        client = _Lines(port)
        for _ in range(200):
            client.sock.sendall(b"?WATCH=" + b"[" * 990 + b"\n")
            error = client.next("ERROR")
            assert "nested deeper than" in str(error["message"])
        client.sock.sendall(b"?VERSION;\n")
        assert client.next("VERSION")["proto_major"] == 3  # still served
        client.sock.close()
        time.sleep(0.5)
        out = _stop(proc)
    assert "Traceback" not in out and "RecursionError" not in out, out
    lines = [x for x in out.splitlines() if "nested deeper" in x or "request errors" in x]
    assert len(lines) <= 3, lines  # 200 requests in well under 20 s: one line, one count
    assert "more request errors not logged" in lines[-1], lines


def test_a_request_without_terminator_is_answered_as_gpsd_does(tmp_path: Path) -> None:
    """Issue 11: gps3 sends ?WATCH={...} with no ';' and no newline; a request whose JSON is
    cut between two reads is still joined."""
    port = free_port()
    with daemon(_config(tmp_path, port, "sim:?seed=14&speed=10")) as proc:
        gps3 = _Lines(port)
        gps3.sock.sendall(b'?WATCH={"enable":true,"json":true}')
        assert gps3.next("TPV")["mode"] in (1, 2, 3)
        split = _Lines(port)
        split.sock.sendall(b'?WATCH={"enable":true,')
        time.sleep(0.3)
        split.sock.sendall(b'"json":true}')
        assert split.next("WATCH")["json"] is True
        assert split.next("TPV")["mode"] in (1, 2, 3)
        overlong = _Lines(port)
        overlong.sock.sendall(b"?WATCH=" + b" " * 2000)  # the bound holds without a newline
        with pytest.raises((AssertionError, ConnectionResetError)):
            overlong.next("WATCH")
        for c in (gps3, split, overlong):
            c.sock.close()
        out = _stop(proc)
    assert "request line over 1024 bytes" in out


@pytest.mark.parametrize("rcvbuf_bytes", [4096, 4 * 1024 * 1024])
def test_a_client_that_stops_reading_is_dropped_after_5_s_of_output(
    tmp_path: Path, rcvbuf_bytes: int
) -> None:
    """Item 8: a watcher that never reads is dropped once 5 s of its output wait unread,
    whether they wait in our buffers (a small receive buffer) or in its own kernel receive
    queue (a large one: TCP has acknowledged those bytes)."""
    port = free_port()
    with daemon(_config(tmp_path, port, "sim:?seed=15&speed=5")) as proc:
        Client(port).close()  # listening
        sock = socket.socket()
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf_bytes)
        sock.connect(("127.0.0.1", port))
        sock.sendall(b'?WATCH={"enable":true,"json":true};\n')
        t0 = time.monotonic()
        error = 0
        while not error and time.monotonic() - t0 < 20.0:
            time.sleep(0.25)
            error = sock.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR)  # RST: ECONNRESET
        elapsed_s = time.monotonic() - t0
        sock.close()
        reader = Client(port)  # the others are still served
        reader.until(lambda o: len(_tpvs(o)) >= 2)
        reader.close()
        out = _stop(proc)
    assert error, f"not dropped in {elapsed_s:.1f} s: {out}"
    assert 4.5 < elapsed_s < 12.0, elapsed_s
    assert "it stopped reading" in out


def _nmea(body: str) -> bytes:
    checksum = 0
    for ch in body.encode():
        checksum ^= ch
    return f"${body}*{checksum:02X}\r\n".encode()


def _session(seconds: int, bad: dict[int, tuple[str, str]]) -> bytes:
    """GGA + RMC at 52 30' N 13 E, one a second; ``bad`` replaces (lat, lon) at some."""
    out = b""
    for k in range(seconds):
        hhmmss = f"1200{k // 60:02d}"[:4] + f"{k % 60:02d}"
        lat, lon = bad.get(k, ("5230.0000", "01300.0000"))
        out += _nmea(f"GPGGA,{hhmmss}.00,{lat},N,{lon},E,1,09,0.9,40.0,M,45.0,M,,")
        out += _nmea(f"GPRMC,{hhmmss}.00,A,{lat},N,{lon},E,0.0,0.0,211226,,,A")
    return out


BAD_FIELDS = {5: ("5230.0000", "20000.0000"), 8: ("5275.0000", "01300.0000")}


def test_impossible_nmea_fields_are_rejected_and_counted(tmp_path: Path) -> None:
    """Item 9: longitude 200 degrees and 75 minutes never reach a client (not even as the
    MARKOVGPS raw fix), and ``decode --counters`` counts them."""
    session = _session(12, BAD_FIELDS)
    recorded = tmp_path / "bad.nmea"
    recorded.write_bytes(session)
    decoded = subprocess.run(
        [*CLI, "decode", "--counters", str(recorded)],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    assert "out_of_range=4" in decoded.stderr, decoded.stderr  # GGA and RMC, twice
    lons = [json.loads(x).get("lon") for x in decoded.stdout.splitlines()]
    assert lons and all(lon is None or abs(lon - 13.0) < 1e-9 for lon in lons)
    port = free_port()
    master, slave = pty.openpty()
    link = tmp_path / "gps0"
    link.symlink_to(os.ttyname(slave))
    try:
        with daemon(_config(tmp_path, port, f"serial:{link}")) as proc:
            client = Client(port)
            time.sleep(1.0)  # the device is open
            for k in range(0, len(session), 512):
                os.write(master, session[k : k + 512])
                time.sleep(0.05)
            objs = client.until(lambda o: len(_tpvs(o)) >= 8)
            client.close()
            _stop(proc)
    finally:
        os.close(master)
        os.close(slave)
    raw = [(o["rawLat"], o["rawLon"]) for o in objs if o.get("class") == "MARKOVGPS"]
    tpv = [(o["lat"], o["lon"]) for o in _tpvs(objs)]
    assert raw and tpv
    for lat, lon in raw + tpv:
        assert abs(lat - 52.5) < 0.01 and abs(lon - 13.0) < 0.01, (lat, lon)
