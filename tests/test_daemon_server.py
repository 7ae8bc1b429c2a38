"""The gpsd-protocol server over real loopback and Unix sockets (asyncio clients)."""

from __future__ import annotations

import asyncio
import datetime as dt
import json
import random
import socket
import stat
from collections.abc import Awaitable, Callable
from pathlib import Path

import pytest

from markovgps.daemon.service import gpsd_json
from markovgps.daemon.service.server import GpsdServer
from markovgps.daemon.service.socket_activation import ActivatedSocket

TIMEOUT_S = 10.0
DEVICE = "/dev/ttyUSB0"


def run(coro_fn: Callable[[], Awaitable[None]]) -> None:
    async def bounded() -> None:
        await asyncio.wait_for(coro_fn(), timeout=60.0)

    asyncio.run(bounded())


def check_report_line(line: bytes) -> dict[str, object]:
    """A server line: CR LF, compact, class first, never null."""
    assert line.endswith(b"\r\n"), line
    text = line[:-2].decode("ascii")
    assert text.startswith('{"class":"'), text
    assert "null" not in text and ", " not in text and '": ' not in text
    obj = json.loads(text)

    def no_none(value: object) -> None:
        assert value is not None
        if isinstance(value, dict):
            for v in value.values():
                no_none(v)
        elif isinstance(value, list):
            for v in value:
                no_none(v)

    no_none(obj)
    return dict(obj)


class Client:
    """A test client that reads gpsd lines."""

    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.reader, self.writer = reader, writer

    async def line(self) -> dict[str, object]:
        raw = await asyncio.wait_for(self.reader.readline(), TIMEOUT_S)
        assert raw, "connection closed"
        return check_report_line(raw)

    async def send(self, data: bytes) -> None:
        self.writer.write(data)
        await self.writer.drain()

    async def until(self, cls: str) -> dict[str, object]:
        while True:
            obj = await self.line()
            if obj["class"] == cls:
                return obj

    def close(self) -> None:
        self.writer.close()


async def connect(port: int) -> Client:
    reader, writer = await asyncio.open_connection("127.0.0.1", port)
    client = Client(reader, writer)
    banner = await client.line()
    assert banner["class"] == "VERSION"
    return client


async def watching(port: int, watch: bytes = b'?WATCH={"enable":true,"json":true}\n') -> Client:
    client = await connect(port)
    await client.send(watch)
    assert (await client.line())["class"] == "DEVICES"
    assert (await client.line())["class"] == "WATCH"
    return client


async def started(**kwargs: int) -> tuple[GpsdServer, int]:
    server = GpsdServer(**kwargs)
    port = await server.listen_tcp("127.0.0.1", 0)
    server.device_changed(
        gpsd_json.device_object(DEVICE, driver="NMEA0183", activated_s=1.0e9, bps=9600),
        activated=True,
    )
    return server, port


def tpv(seq: int, device: str = DEVICE) -> dict[str, object]:
    return {"class": "TPV", "device": device, "mode": 3, "time": gpsd_json.iso8601_ms(1e9 + seq),
            "lat": 45.0, "lon": 7.0}  # fmt: skip


def seq_of(obj: dict[str, object]) -> int:
    return round(_iso_to_s(str(obj["time"])) - 1e9)


def _iso_to_s(text: str) -> float:
    return dt.datetime.strptime(text, "%Y-%m-%dT%H:%M:%S.%fZ").replace(tzinfo=dt.UTC).timestamp()


# -- session basics ----------------------------------------------------------------------------


def test_banner_watch_reply_and_poll() -> None:
    async def body() -> None:
        server, port = await started()
        client = await connect(port)
        await client.send(b'?WATCH={"enable":true,"json":true};?POLL;\r\n')
        devices = await client.line()
        assert devices["class"] == "DEVICES"
        assert [d["path"] for d in devices["devices"]] == [DEVICE]  # type: ignore[union-attr]
        watch = await client.line()
        assert watch == {"class": "WATCH", "enable": True, "json": True, "nmea": False,
                         "raw": 0, "scaled": False, "timing": False, "split24": False,
                         "pps": False}  # fmt: skip
        poll = await client.line()
        assert poll["class"] == "POLL" and poll["tpv"] == [] and poll["active"] == 0
        server.publish_tpv(tpv(1))
        server.publish_sky({"class": "SKY", "device": DEVICE, "hdop": 1.5})
        server.publish_gst({"class": "GST", "device": DEVICE, "lat": 1.0})
        assert seq_of(await client.until("TPV")) == 1
        await client.send(b"?POLL;\n")
        poll = await client.until("POLL")
        assert poll["active"] == 1
        assert [seq_of(t) for t in poll["tpv"]] == [1]  # type: ignore[union-attr]
        assert poll["sky"] == [{"class": "SKY", "device": DEVICE, "hdop": 1.5}]
        assert poll["gst"] == [{"class": "GST", "device": DEVICE, "lat": 1.0}]
        client.close()
        await server.close()

    run(body)


def test_watch_defaults_persist_as_gpsd_does() -> None:
    async def body() -> None:
        server, port = await started()
        client = await connect(port)
        await client.send(b'?WATCH={"json":true,"pps":true}\n')
        watch = await client.until("WATCH")
        assert (watch["enable"], watch["json"], watch["pps"]) == (True, True, True)
        await client.send(b'?WATCH={"nmea":true}\n')  # json kept, pps reset, enable default
        watch = await client.until("WATCH")
        assert (watch["enable"], watch["json"], watch["nmea"], watch["pps"]) == (
            True, True, True, False)  # fmt: skip
        await client.send(b'?WATCH={"enable":false}\n')
        watch = await client.until("WATCH")
        assert (watch["enable"], watch["json"]) == (False, True)
        client.close()
        await server.close()

    run(body)


def test_requests_and_errors_like_gpsd() -> None:
    async def body() -> None:
        server, port = await started()
        client = await connect(port)
        await client.send(b"?VERSION;?DEVICES;\n")
        assert (await client.line())["class"] == "VERSION"
        assert (await client.line())["class"] == "DEVICES"
        await client.send(b"?FOO;\n")
        assert (await client.line())["message"] == "Unrecognized request '?FOO;'"
        await client.send(b'?WATCH={"enable":"yes"}\n')
        assert str((await client.line())["message"]).startswith("Invalid WATCH")
        assert (await client.line())["class"] == "DEVICES"
        assert (await client.line())["class"] == "WATCH"
        await client.send(b'?WATCH={"enable":tr\n')  # half-written JSON
        assert str((await client.line())["message"]).startswith("Invalid WATCH")
        await client.until("WATCH")
        await client.send(b'?WATCH={"device":"/dev/nothing"}\n')
        assert (await client.line())["message"] == "No such device as /dev/nothing"
        await client.send(b"?DEVICE;\n")
        assert (await client.line())["path"] == DEVICE
        await client.send(b'?DEVICE={"path":"' + DEVICE.encode() + b'"}\n')
        assert (await client.line())["path"] == DEVICE
        await client.send(b'?DEVICE={"path":"' + DEVICE.encode() + b'","bps":4800}\n')
        error = await client.line()
        assert error["class"] == "ERROR" and "DEVICE configuration" in str(error["message"])
        await client.send(b'hello\n\x00\x01\xff\n{"class":"TPV"}\n?VERSION;\n')
        assert (await client.line())["class"] == "VERSION"  # the rest was ignored
        client.close()
        await server.close()

    run(body)


def test_garbage_never_crashes_the_server() -> None:
    async def body() -> None:
        server, port = await started(max_line_bytes=256)
        rng = random.Random(42)
        for _ in range(20):
            client = await connect(port)
            chunks = [bytes(rng.randrange(256) for _ in range(rng.randrange(1, 200)))
                      for _ in range(5)]  # fmt: skip
            fragments = [b"?WATCH={", b"?POLL", b'?DEVICE={"path":', b"?", b";;;", b"?WATCH=[1]"]
            payload = b"\n".join(chunks + [rng.choice(fragments) for _ in range(5)])
            await client.send(payload + b"\n?VERSION;\n")
            # Every reply is a proper report; the session survives up to our ?VERSION.
            while (await client.line())["class"] != "VERSION":
                pass
            client.close()
        probe = await connect(port)
        probe.close()
        await server.close()

    run(body)


@pytest.mark.parametrize("ending", [b"", b"\n"])
def test_overlong_line_drops_only_that_client(ending: bytes) -> None:
    async def body() -> None:
        server, port = await started(max_line_bytes=1024)
        other = await watching(port)
        endless = await connect(port)
        await endless.send(b"?" + b"W" * 5000 + ending)
        assert await asyncio.wait_for(endless.reader.read(), TIMEOUT_S) == b""  # closed
        assert server.counters.dropped_overlong == 1
        server.publish_tpv(tpv(7))
        assert seq_of(await other.until("TPV")) == 7
        other.close()
        await server.close()

    run(body)


# -- streams -------------------------------------------------------------------------------------


def test_device_filter_extension_opt_out_and_nmea_passthrough() -> None:
    async def ordered() -> None:
        server, port = await started()
        server.device_changed(gpsd_json.device_object("/dev/other"), activated=True)
        only_ours = await watching(port, b'?WATCH={"enable":true,"json":true,"device":"'
                                   + DEVICE.encode() + b'"}\n')  # fmt: skip
        no_ext = await watching(port, b'?WATCH={"enable":true,"json":true,"markovgps":false}\n')
        nmea = await watching(port, b'?WATCH={"enable":true,"nmea":true}\n')
        raw = await watching(port, b'?WATCH={"enable":true,"raw":1}\n')
        sentence = b"$GPGGA,131519.00,4153.85990,N,08738.63638,W,2,12,0.95,218.1,M,-33.8,M,,*61\r\n"
        server.publish_nmea(sentence, DEVICE)
        server.publish_tpv(tpv(1, "/dev/other"))
        server.publish_extension({"class": "MARKOVGPS", "device": DEVICE, "nis": 1.0})
        server.publish_tpv(tpv(2))
        assert (await only_ours.line())["class"] == "MARKOVGPS"
        assert seq_of(await only_ours.line()) == 2
        assert seq_of(await no_ext.line()) == 1
        assert seq_of(await no_ext.line()) == 2  # no MARKOVGPS in between
        for client in (nmea, raw):
            got = await asyncio.wait_for(client.reader.readline(), TIMEOUT_S)
            assert got == sentence
        for client in (only_ours, no_ext, nmea, raw):
            client.close()
        await server.close()

    run(ordered)


def test_device_lost_sends_deactivation_and_no_fix() -> None:
    async def body() -> None:
        server, port = await started()
        client = await watching(port)
        device = gpsd_json.device_object(DEVICE, driver="NMEA0183", activated_s=1.0e9)
        server.device_changed(device, activated=False)
        assert await client.line() == {"class": "DEVICE", "path": DEVICE, "activated": 0}
        assert await client.line() == {"class": "TPV", "device": DEVICE, "mode": 1}
        await client.send(b"?DEVICES;?POLL;\n")
        devices = await client.line()
        assert "activated" not in devices["devices"][0]  # type: ignore[index]
        poll = await client.line()
        assert poll["tpv"] == [{"class": "TPV", "device": DEVICE, "mode": 1}]
        server.device_changed(device, activated=True)
        assert (await client.line())["activated"] == "2001-09-09T01:46:40.000Z"
        client.close()
        await server.close()

    run(body)


async def _read_tpvs(client: Client, count: int) -> list[int]:
    seqs: list[int] = []
    while len(seqs) < count:
        obj = await client.line()
        if obj["class"] == "TPV":
            seqs.append(seq_of(obj))
    return seqs


def test_hundred_clients_each_get_every_tpv() -> None:
    async def body() -> None:
        server, port = await started()
        clients = [await watching(port) for _ in range(100)]
        assert server.json_watcher_count == 100
        readers = [asyncio.ensure_future(_read_tpvs(c, 50)) for c in clients]
        for seq in range(50):
            server.publish_tpv(tpv(seq))
            server.publish_extension({"class": "MARKOVGPS", "device": DEVICE, "nEpochs": seq})
            await asyncio.sleep(0)
        results = await asyncio.gather(*readers)
        assert all(r == list(range(50)) for r in results)
        for c in clients:
            c.close()
        await server.close()

    run(body)


def test_slow_client_is_dropped_and_others_get_every_tpv() -> None:
    async def body() -> None:
        server, port = await started(client_buffer_bytes=64 * 1024)
        fast = [await watching(port) for _ in range(3)]
        slow = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        slow.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        slow.connect(("127.0.0.1", port))
        slow.sendall(b'?WATCH={"enable":true,"json":true}\n')  # and never reads again
        while server.json_watcher_count < 4:
            await asyncio.sleep(0.01)
        sent = 0
        readers = [asyncio.ensure_future(_read_all(c)) for c in fast]
        while server.counters.dropped_slow == 0 and sent < 200_000:
            for _ in range(20):
                server.publish_tpv(tpv(sent))
                sent += 1
            await asyncio.sleep(0)
        assert server.counters.dropped_slow == 1
        for _ in range(10):  # still streaming after the drop
            server.publish_tpv(tpv(sent))
            sent += 1
        server.publish_tpv({"class": "TPV", "device": DEVICE, "mode": 0})  # end marker
        results = await asyncio.gather(*readers)
        assert all(r == list(range(sent)) for r in results)
        assert server.counters.dropped_slow == 1
        slow.close()
        for c in fast:
            c.close()
        await server.close()

    run(body)


async def _read_all(client: Client) -> list[int]:
    seqs: list[int] = []
    while True:
        obj = await client.line()
        if obj["class"] == "TPV":
            if obj["mode"] == 0:
                return seqs
            seqs.append(seq_of(obj))


def test_client_limit_refuses_extra_connections() -> None:
    async def body() -> None:
        server, port = await started(max_clients=2)
        first, second = await connect(port), await connect(port)
        reader, writer = await asyncio.open_connection("127.0.0.1", port)
        assert await asyncio.wait_for(reader.read(), TIMEOUT_S) == b""
        assert server.counters.refused_full == 1
        writer.close()
        first.close()
        second.close()
        await server.close()

    run(body)


# -- other listeners -------------------------------------------------------------------------------


@pytest.fixture
def short_tmp(tmp_path_factory: pytest.TempPathFactory) -> Path:
    # Unix socket paths must stay under 108 bytes.
    return Path(tmp_path_factory.mktemp("s", numbered=True))


def test_unix_listener(short_tmp: Path) -> None:
    path = short_tmp / "gpsd.sock"

    async def body() -> None:
        server = GpsdServer()
        await server.listen_unix(path)
        assert stat.S_ISSOCK(path.stat().st_mode)
        assert stat.S_IMODE(path.stat().st_mode) == 0o666
        reader, writer = await asyncio.open_unix_connection(str(path))
        banner = check_report_line(await asyncio.wait_for(reader.readline(), TIMEOUT_S))
        assert banner["class"] == "VERSION"
        writer.close()
        await server.close()
        assert not path.exists()

    run(body)


def test_plain_nmea_listener() -> None:
    async def body() -> None:
        server = GpsdServer()
        port = await server.listen_nmea_tcp("127.0.0.1", 0)
        reader, writer = await asyncio.open_connection("127.0.0.1", port)
        writer.write(b"?WATCH={}\nanything\n")  # input is ignored
        while server.nmea_client_count < 1:
            await asyncio.sleep(0.01)
        data = b"$GPGGA,,,,,,0,,,,,,,,*66\r\n$GPRMC,,V,,,,,,,,,,N*53\r\n"
        server.publish_smoothed_nmea(data)
        assert await asyncio.wait_for(reader.readexactly(len(data)), TIMEOUT_S) == data
        writer.close()
        await server.close()

    run(body)


def test_idle_non_watchers_are_closed_watchers_are_not() -> None:
    async def body() -> None:
        server = GpsdServer(idle_timeout_s=0.2)
        port = await server.listen_tcp("127.0.0.1", 0)
        watcher = await watching(port)
        idle = await connect(port)
        assert await asyncio.wait_for(idle.reader.read(), TIMEOUT_S) == b""  # closed
        server.publish_tpv(tpv(3))
        assert seq_of(await watcher.until("TPV")) == 3
        watcher.close()
        await server.close()

    run(body)


def test_raw_2_watchers_get_binary_packets_others_do_not() -> None:
    async def body() -> None:
        server, port = await started()
        super_raw = await watching(port, b'?WATCH={"enable":true,"raw":2}\n')
        json_only = await watching(port)
        packet = bytes([0x10, 0x8F, 0xAB, 0x00, 0x10, 0x10, 0x10, 0x03])  # a TSIP frame
        server.publish_raw(packet, DEVICE)
        server.publish_tpv(tpv(1))
        assert (
            await asyncio.wait_for(super_raw.reader.readexactly(len(packet)), TIMEOUT_S) == packet
        )
        assert seq_of(await json_only.line()) == 1  # the packet did not come first
        super_raw.close()
        json_only.close()
        await server.close()

    run(body)


def test_start_listeners_binds_the_configured_addresses(short_tmp: Path) -> None:
    path = short_tmp / "m.sock"

    async def body() -> None:
        server = GpsdServer()
        described = await server.start_listeners(
            tcp=[("::1", 0)], unix=[path], nmea_tcp=[("127.0.0.1", 0)], activated=[]
        )
        assert [d.split(":")[0] for d in described] == ["gpsd-json", "gpsd-json", "nmea"]
        json_port = int(described[0].rsplit(":", 1)[1])
        nmea_port = int(described[2].rsplit(":", 1)[1])
        reader, writer = await asyncio.open_connection("::1", json_port)
        assert check_report_line(await reader.readline())["class"] == "VERSION"
        unix_reader, unix_writer = await asyncio.open_unix_connection(str(path))
        assert check_report_line(await unix_reader.readline())["class"] == "VERSION"
        nmea_reader, nmea_writer = await asyncio.open_connection("127.0.0.1", nmea_port)
        while server.nmea_client_count < 1:
            await asyncio.sleep(0.01)
        server.publish_smoothed_nmea(b"$GPGGA,,,,,,0,,,,,,,,*66\r\n")
        assert await asyncio.wait_for(nmea_reader.readline(), TIMEOUT_S) == (
            b"$GPGGA,,,,,,0,,,,,,,,*66\r\n"
        )
        for w in (writer, unix_writer, nmea_writer):
            w.close()
        await server.close()

    run(body)


def test_start_listeners_prefers_activated_sockets_by_name() -> None:
    async def body() -> None:
        json_sock = socket.create_server(("127.0.0.1", 0))
        nmea_sock = socket.create_server(("127.0.0.1", 0))
        activated = [ActivatedSocket("gpsd-json", json_sock), ActivatedSocket("nmea", nmea_sock)]
        server = GpsdServer()
        described = await server.start_listeners(tcp=[("127.0.0.1", 0)], activated=activated)
        assert len(described) == 2  # the configured TCP address was not bound
        json_client = await connect(json_sock.getsockname()[1])
        reader, writer = await asyncio.open_connection("127.0.0.1", nmea_sock.getsockname()[1])
        while server.nmea_client_count < 1:
            await asyncio.sleep(0.01)
        server.publish_smoothed_nmea(b"$X*58\r\n")
        assert await asyncio.wait_for(reader.readline(), TIMEOUT_S) == b"$X*58\r\n"
        json_client.close()
        writer.close()
        await server.close()

    run(body)


def test_unix_listener_replaces_stale_sockets_but_not_live_ones(short_tmp: Path) -> None:
    path = short_tmp / "busy.sock"

    async def body() -> None:
        stale = socket.socket(socket.AF_UNIX)
        stale.bind(str(path))
        stale.close()  # the file stays, nobody listens: taken over
        first = GpsdServer()
        await first.listen_unix(path)
        second = GpsdServer()
        with pytest.raises(OSError, match="another process"):
            await second.listen_unix(path)
        reader, writer = await asyncio.open_unix_connection(str(path))
        assert check_report_line(await reader.readline())["class"] == "VERSION"
        writer.close()
        await second.close()
        await first.close()

    run(body)
