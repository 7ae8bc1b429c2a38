"""The daemon under attack (issue 12): signals, bad files, bad clients, absurd values.

Every test runs ``markovgps run`` (or ``check-config``) as a process, on loopback or a pty,
and checks what a user or systemd would see: exit status, time, log lines, files.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from conftest import free_port
from test_daemon_e2e import Client, _config, _stop, _tpvs, daemon

from markovgps.drivers.sources.sim import SimSource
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
    assert len(saved["x"]) == 12
    (recording,) = rec_dir.glob("*.rec")
    replayed = subprocess.run(
        [*CLI, "decode", str(recording)], capture_output=True, text=True, timeout=60, check=True
    )
    assert replayed.stdout.count('"class":"TPV"') >= 3
