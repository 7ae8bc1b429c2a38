"""Socket activation: a pre-bound listening socket handed to a child as systemd does."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time

import pytest
from conftest import require_program

from markovgps.daemon.service.socket_activation import listen_sockets

# Adopts the inherited sockets, prints their names, serves until one client has come and gone.
CHILD = """
import asyncio
from markovgps.daemon.service.server import GpsdServer
from markovgps.daemon.service.socket_activation import listen_sockets

async def main():
    sockets = listen_sockets()
    print(",".join(s.name for s in sockets), flush=True)
    server = GpsdServer()
    for activated in sockets:
        await server.adopt_listener(activated.sock)
    while server.counters.connections == 0 or server.client_count:
        await asyncio.sleep(0.02)
    await server.close()

asyncio.run(asyncio.wait_for(main(), 20))
"""


def _banner(port: int) -> bytes:
    deadline = time.monotonic() + 10.0
    while True:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=10.0) as conn:
                return conn.makefile("rb").readline()
        except ConnectionRefusedError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)


def test_child_serves_on_an_inherited_listening_socket() -> None:
    listener = socket.create_server(("127.0.0.1", 0))
    port = listener.getsockname()[1]
    fd = listener.fileno()
    # Move the socket to fd 3 and name the process's own pid, then exec the server, as
    # systemd does between fork and exec.
    launcher = (
        "import os, sys\n"
        f"os.dup2({fd}, 3)\n"
        f"os.close({fd})\n"
        "os.environ.update(LISTEN_PID=str(os.getpid()), LISTEN_FDS='1',"
        " LISTEN_FDNAMES='gpsd-json')\n"
        "os.execv(sys.executable, [sys.executable, '-c', sys.argv[1]])\n"
    )
    child = subprocess.Popen([sys.executable, "-c", launcher, CHILD], pass_fds=(fd,),
                             stdout=subprocess.PIPE, text=True)  # fmt: skip
    listener.close()
    try:
        assert _banner(port).startswith(b'{"class":"VERSION"')
        out, _ = child.communicate(timeout=20)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait(5)
    assert out.strip() == "gpsd-json"
    assert child.returncode == 0


def test_systemd_socket_activate_hands_over_the_socket() -> None:
    tool = require_program("systemd-socket-activate")
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    child = subprocess.Popen([tool, "-l", f"127.0.0.1:{port}", "--fdname=gpsd-json",
                              sys.executable, "-c", CHILD],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        assert _banner(port).startswith(b'{"class":"VERSION"')
        out, err = child.communicate(timeout=20)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait(5)
    assert out.strip() == "gpsd-json", err


def test_environment_for_another_process_is_ignored_and_cleared() -> None:
    env = {"LISTEN_PID": str(os.getpid() + 1), "LISTEN_FDS": "1", "LISTEN_FDNAMES": "x"}
    assert listen_sockets(env) == []
    assert env == {}
    assert listen_sockets({}) == []
    assert listen_sockets({"LISTEN_PID": "abc", "LISTEN_FDS": "1"}) == []


@pytest.mark.parametrize("kind", ["pipe", "udp", "unlistened"])
def test_descriptors_that_are_not_listening_stream_sockets_are_skipped(kind: str) -> None:
    setup = {
        "pipe": "r, w = os.pipe(); os.dup2(r, 3)",
        "udp": "s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); os.dup2(s.fileno(), 3)",
        "unlistened": "s = socket.socket(); os.dup2(s.fileno(), 3)",
    }[kind]
    code = (
        "import os, socket\n"
        f"{setup}\n"
        "from markovgps.daemon.service.socket_activation import listen_sockets\n"
        "env = {'LISTEN_PID': str(os.getpid()), 'LISTEN_FDS': '1'}\n"
        "print(len(listen_sockets(env)))\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            timeout=20, check=True)  # fmt: skip
    assert result.stdout.strip() == "0"
    assert "ignored" in result.stderr
