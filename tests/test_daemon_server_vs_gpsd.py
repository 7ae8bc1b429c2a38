"""Our server and a real gpsd (no devices attached) answer the same requests the same way.

gpsd is started in the foreground on a free loopback port; each request sequence goes to both
servers on fresh connections and the replies must be byte-identical once the ``time`` of a POLL
(wall clock) is blanked. Where we deliberately differ from gpsd 3.22 (we report an ERROR for a
WATCH argument of the wrong type, and we treat input line by line), no comparison is made.
"""

from __future__ import annotations

import asyncio
import os
import re
import shutil
import socket
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from conftest import free_port, require

from markovgps.daemon.service.server import GpsdServer

SEQUENCES = [
    [b'?WATCH={"enable":true,"json":true}\n'],
    [b"?DEVICES;\n", b"?POLL;\n"],
    [b'?WATCH={"enable":true}?POLL;\n'],
    # WATCH persistence: json/nmea/raw kept, pps/split24/scaled reset, enable defaults to true
    [
        b'?WATCH={"json":true,"pps":true,"split24":true}\n',
        b'?WATCH={"nmea":true}\n',
        b'?WATCH={"raw":1,"enable":false}\n',
        b'?WATCH={"scaled":true}\n',
        b"?WATCH;\n",
    ],
    [b'?WATCH={"enable":true,"json":true,"unknown_member":7}\n'],
    [b'?WATCH={"device":"/dev/nothing"}\n'],
    [b'?WATCH={"enable":true,"json":true};?POLL;?DEVICES;\n'],
]
_POLL_TIME = re.compile(rb'("class":"POLL","time":")[^"]*"')


@pytest.fixture(scope="module")
def gpsd_port(tmp_path_factory: pytest.TempPathFactory) -> Iterator[int]:
    search = os.pathsep.join([os.environ.get("PATH", ""), "/usr/sbin", "/sbin"])
    gpsd = shutil.which("gpsd", path=search)
    require(gpsd is not None, "gpsd is not installed (Debian package gpsd)")
    assert gpsd is not None
    port = free_port()
    control = Path(tmp_path_factory.mktemp("g")) / "gpsd.sock"
    proc = subprocess.Popen([gpsd, "-N", "-n", "-S", str(port), "-F", str(control)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    try:
        deadline = time.monotonic() + 10.0
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1.0).close()
                break
            except OSError:
                if time.monotonic() > deadline or proc.poll() is not None:
                    pytest.fail("gpsd did not start listening")
                time.sleep(0.05)
        yield port
    finally:
        proc.terminate()
        proc.wait(10)


async def _exchange(port: int, requests: list[bytes]) -> list[bytes]:
    reader, writer = await asyncio.open_connection("127.0.0.1", port)
    await asyncio.wait_for(reader.readline(), 10.0)  # VERSION banner (the releases differ)
    replies = []
    for request in requests:
        writer.write(request)
        await writer.drain()
        # gpsd answers a request in one write; collect lines until none follow for a while
        lines = [await asyncio.wait_for(reader.readline(), 10.0)]
        while True:
            try:
                lines.append(await asyncio.wait_for(reader.readline(), 0.2))
            except TimeoutError:
                break
        replies.append(_POLL_TIME.sub(rb'\1"', b"".join(lines)))
    writer.close()
    return replies


@pytest.mark.parametrize("requests", SEQUENCES, ids=lambda r: r[0].decode()[:30])
def test_same_replies_as_gpsd(gpsd_port: int, requests: list[bytes]) -> None:
    async def body() -> tuple[list[bytes], list[bytes]]:
        server = GpsdServer()
        ours = await server.listen_tcp("127.0.0.1", 0)
        try:
            return await _exchange(ours, requests), await _exchange(gpsd_port, requests)
        finally:
            await server.close()

    ours, theirs = asyncio.run(asyncio.wait_for(body(), 30.0))
    assert ours == theirs
