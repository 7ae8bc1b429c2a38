"""The gpsd-protocol server: listeners, client sessions, and the publisher the pipeline calls.

One :class:`GpsdServer` serves gpsd's JSON protocol on any number of TCP and Unix listeners
(bound by itself or handed over by systemd socket activation) and, optionally, plain NMEA on
extra TCP listeners for NMEA-only consumers.

Publisher API (call from the event loop's thread; every call returns at once):

* :meth:`GpsdServer.publish_tpv`, :meth:`~GpsdServer.publish_gst`,
  :meth:`~GpsdServer.publish_sky`: a gpsd report dict (from :mod:`.gpsd_json`); it is encoded
  once, cached for ``?POLL`` and written to every JSON watcher whose device filter matches.
* :meth:`~GpsdServer.publish_extension`: a MARKOVGPS object, to JSON watchers that did not turn
  it off (``?WATCH={"markovgps":false}``).
* :meth:`~GpsdServer.publish_nmea`: one received sentence (bytes, with its own line ending),
  byte for byte to clients watching with ``nmea`` or ``raw`` (``gpspipe -r``). Call it before
  publishing the JSON the sentence produced, as gpsd does.
* :meth:`~GpsdServer.publish_raw`: one binary packet (TSIP, DCOL) exactly as received, to
  ``raw:2`` ("super-raw") watchers.
* :meth:`~GpsdServer.publish_smoothed_nmea`: sentences for the plain-NMEA listeners.
* :meth:`~GpsdServer.device_changed`: a DEVICE object when a device is identified or lost; a
  lost device also gets gpsd's ``"activated":0`` notice and a no-fix TPV.

Listeners are opened with :meth:`GpsdServer.start_listeners` (socket-activated ones when
systemd passed any, otherwise the configured addresses) or one by one (``listen_tcp``,
``listen_unix``, ``listen_nmea_tcp``, ``adopt_listener``).

A client never holds anyone else up: every write goes to the client's transport without
waiting, and a client whose unsent output would exceed ``client_buffer_bytes`` is dropped
(its connection aborted); each accepted socket's kernel send buffer is capped as well
(``socket_send_buffer_bytes``), so a stalled client costs a bounded amount of memory and is
noticed quickly. A request line longer than ``max_line_bytes`` drops the client too, and, as
in gpsd, a client that is not watching and sends nothing for ``idle_timeout_s`` is closed.
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import logging
import os
import socket
import stat
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import cast

from markovgps.daemon.service import gpsd_json
from markovgps.daemon.service.client_requests import (
    BadCommand,
    Command,
    WatchPolicy,
    apply_watch,
    device_request_path,
    is_complete_request,
    is_device_change,
    parse_line,
)
from markovgps.daemon.service.socket_activation import ActivatedSocket, listen_sockets

log = logging.getLogger(__name__)

DEFAULT_PORT = 2948  # one above gpsd's 2947, so both can run side by side
NMEA_FD_NAME = "nmea"  # FileDescriptorName= of socket-activated plain-NMEA listeners
_Report = Mapping[str, object]


def _unix_socket_in_use(path: str) -> bool:
    """True when something accepts connections on the Unix socket ``path``."""
    try:
        if not stat.S_ISSOCK(os.stat(path).st_mode):
            return False
    except FileNotFoundError:
        return False
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as probe:
        probe.settimeout(1.0)
        try:
            probe.connect(path)
        except OSError:
            return False
    return True


@dataclass(slots=True)
class ServerCounters:
    """Running totals of what the server refused or dropped."""

    connections: int = 0
    refused_full: int = 0
    dropped_slow: int = 0
    dropped_overlong: int = 0


class _Peer(asyncio.Protocol):
    """A connection with a bounded output: writes never wait, overflow drops the peer."""

    def __init__(self, server: GpsdServer) -> None:
        self.server = server
        self.transport: asyncio.Transport | None = None

    @property
    def name(self) -> str:
        if self.transport is None:
            return "?"
        peer = self.transport.get_extra_info("peername")
        return str(peer) if peer else "unix"

    def _accept(self, transport: asyncio.BaseTransport) -> bool:
        """Take the connection (or refuse it when the server is full)."""
        self.transport = cast(asyncio.Transport, transport)  # stream servers only
        if not self.server._admit(self):
            self.transport.close()
            self.transport = None
            return False
        sndbuf = self.server.socket_send_buffer_bytes
        sock = self.transport.get_extra_info("socket")
        if sndbuf is not None and sock is not None:
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, sndbuf)
        return True

    def send(self, data: bytes) -> None:
        transport = self.transport
        if transport is None or transport.is_closing():
            return
        if transport.get_write_buffer_size() + len(data) > self.server.client_buffer_bytes:
            self.server.counters.dropped_slow += 1
            log.warning("dropping client %s: it stopped reading (output buffer full)", self.name)
            self.drop()
            return
        transport.write(data)

    def drop(self) -> None:
        self.server._forget(self)
        if self.transport is not None:
            self.transport.abort()

    def connection_lost(self, exc: Exception | None) -> None:
        self.server._forget(self)
        self.transport = None


class _GpsdClient(_Peer):
    """One gpsd-protocol client: its request parser and its WATCH policy."""

    def __init__(self, server: GpsdServer) -> None:
        super().__init__(server)
        self.policy = WatchPolicy()
        self._pending = bytearray()
        self._idle_timer: asyncio.TimerHandle | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        if self._accept(transport):
            self.send(gpsd_json.encode_line(gpsd_json.version_object()))
            self._restart_idle_timer()

    def connection_lost(self, exc: Exception | None) -> None:
        if self._idle_timer is not None:
            self._idle_timer.cancel()
        super().connection_lost(exc)

    def _restart_idle_timer(self) -> None:
        if self._idle_timer is not None:
            self._idle_timer.cancel()
        timeout_s = self.server.idle_timeout_s
        if timeout_s is not None and self.transport is not None:
            self._idle_timer = asyncio.get_running_loop().call_later(timeout_s, self._idle)

    def _idle(self) -> None:
        if self.policy.enable:  # watchers may stay silent for ever
            return
        log.info("closing client %s: no request for %s s", self.name, self.server.idle_timeout_s)
        self.server._forget(self)
        if self.transport is not None:
            self.transport.close()

    @property
    def streams_json(self) -> bool:
        return self.policy.enable and self.policy.json

    @property
    def streams_nmea(self) -> bool:
        return self.policy.enable and (self.policy.nmea or self.policy.raw > 0)

    def data_received(self, data: bytes) -> None:
        self._pending += data
        limit = self.server.max_line_bytes
        while self.transport is not None:
            end = self._pending.find(b"\n")
            if end < 0 or end > limit:
                break
            line = bytes(self._pending[:end])
            del self._pending[: end + 1]
            self._handle_line(line.rstrip(b"\r").decode("ascii", errors="replace"))
            self._restart_idle_timer()
        if self.transport is not None and 0 < len(self._pending) <= limit:
            unterminated = self._pending.decode("ascii", errors="replace")
            if is_complete_request(unterminated):  # gps3: no ";" and no newline
                self._pending.clear()
                self._handle_line(unterminated)
                self._restart_idle_timer()
        if self.transport is not None and (
            len(self._pending) > limit and self._pending.find(b"\n", 0, limit + 1) < 0
        ):
            self.server.counters.dropped_overlong += 1
            log.warning("dropping client %s: request line over %d bytes", self.name, limit)
            self.drop()

    def _handle_line(self, line: str) -> None:
        replies: list[_Report] = []
        for command in parse_line(line):
            if isinstance(command, BadCommand):
                replies.append(gpsd_json.error_object(command.message))
                if command.name == "WATCH":  # gpsd still reports DEVICES and WATCH
                    replies.extend(self._watch(None))
            else:
                replies.extend(self._answer(command))
        if replies:
            self.send(b"".join(gpsd_json.encode_line(r) for r in replies))

    def _answer(self, command: Command) -> list[_Report]:
        server = self.server
        if command.name == "VERSION":
            return [gpsd_json.version_object()]
        if command.name == "DEVICES":
            return [server.devices_report()]
        if command.name == "POLL":
            return [server.poll_report(self.policy)]
        if command.name == "WATCH":
            return self._watch(command.argument)
        return self._device(command.argument)

    def _watch(self, argument: Mapping[str, object] | None) -> list[_Report]:
        replies: list[_Report] = []
        if argument is not None:
            new_policy = apply_watch(self.policy, argument)
            if isinstance(new_policy, str):
                replies.append(gpsd_json.error_object(new_policy))
            elif new_policy.device and new_policy.device not in self.server.devices:
                return [gpsd_json.error_object(f"No such device as {new_policy.device}")]
            else:
                self.policy = new_policy
        p = self.policy
        watch = gpsd_json.watch_object(
            enable=p.enable, json=p.json, nmea=p.nmea, raw=p.raw, scaled=p.scaled,
            timing=p.timing, split24=p.split24, pps=p.pps, device=p.device,
        )  # fmt: skip
        replies.extend((self.server.devices_report(), watch))
        return replies

    def _device(self, argument: Mapping[str, object] | None) -> list[_Report]:
        devices = self.server.devices
        if argument is not None and is_device_change(argument):
            return [gpsd_json.error_object("Can't perform DEVICE configuration: read-only daemon.")]
        path = None if argument is None else device_request_path(argument)
        if path is not None:
            if path not in devices:
                return [gpsd_json.error_object(f"No such device as {path}")]
            return [devices[path]]
        if not devices:
            return [gpsd_json.error_object("No devices attached.")]
        return list(devices.values())


class _NmeaClient(_Peer):
    """A plain-NMEA consumer: input is discarded, smoothed sentences are streamed."""

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self._accept(transport)

    def data_received(self, data: bytes) -> None:
        pass


class GpsdServer:
    """gpsd-compatible server; see the module docstring for the publisher API.

    Parameters
    ----------
    max_clients
        Connections served at once over all listeners; more are closed on accept.
    client_buffer_bytes
        Unsent output a client may accumulate before it is dropped as not reading.
    max_line_bytes
        Longest request line accepted (gpsd allows 80 characters); a longer one drops the
        client.
    socket_send_buffer_bytes
        ``SO_SNDBUF`` set on each accepted socket (``None`` keeps the kernel's autotuning).
    idle_timeout_s
        A client that is not watching and sends no request for this long is closed (gpsd: 15
        minutes); ``None`` never closes.
    """

    def __init__(
        self,
        *,
        max_clients: int = 256,
        client_buffer_bytes: int = 256 * 1024,
        max_line_bytes: int = 1024,
        socket_send_buffer_bytes: int | None = 64 * 1024,
        idle_timeout_s: float | None = 900.0,
    ) -> None:
        self.max_clients = max_clients
        self.client_buffer_bytes = client_buffer_bytes
        self.max_line_bytes = max_line_bytes
        self.socket_send_buffer_bytes = socket_send_buffer_bytes
        self.idle_timeout_s = idle_timeout_s
        self.counters = ServerCounters()
        self.devices: dict[str, _Report] = {}
        self._clients: set[_GpsdClient] = set()
        self._nmea_clients: set[_NmeaClient] = set()
        self._listeners: list[asyncio.Server] = []
        self._own_unix_paths: list[Path] = []
        self._last_tpv: dict[str, _Report] = {}
        self._last_gst: dict[str, _Report] = {}
        self._last_sky: dict[str, _Report] = {}

    # -- listeners ----------------------------------------------------------------------------

    async def listen_tcp(self, host: str = "127.0.0.1", port: int = DEFAULT_PORT) -> int:
        """Serve gpsd JSON on ``host:port`` (0 picks a free port); returns the bound port."""
        loop = asyncio.get_running_loop()
        listener = await loop.create_server(
            lambda: _GpsdClient(self), host, port, backlog=self._backlog(), reuse_address=True
        )
        return self._add_listener(listener)

    async def listen_unix(self, path: str | os.PathLike[str], mode: int = 0o666) -> None:
        """Serve gpsd JSON on a Unix socket at ``path``.

        A stale socket file there is replaced; one that another process still serves raises
        ``OSError(EADDRINUSE)`` rather than being taken over.
        """
        if _unix_socket_in_use(os.fspath(path)):
            raise OSError(errno.EADDRINUSE, f"{os.fspath(path)} is served by another process")
        loop = asyncio.get_running_loop()
        listener = await loop.create_unix_server(
            lambda: _GpsdClient(self), os.fspath(path), backlog=self._backlog()
        )
        Path(path).chmod(mode)
        self._own_unix_paths.append(Path(path))
        self._add_listener(listener)

    async def adopt_listener(self, sock: socket.socket, *, nmea: bool = False) -> None:
        """Serve on an already listening socket (socket activation); it stays ours to close."""
        loop = asyncio.get_running_loop()
        factory = (lambda: _NmeaClient(self)) if nmea else (lambda: _GpsdClient(self))
        if sock.family == socket.AF_UNIX:
            listener = await loop.create_unix_server(factory, sock=sock)
        else:
            listener = await loop.create_server(factory, sock=sock)
        self._add_listener(listener)

    async def listen_nmea_tcp(self, host: str = "127.0.0.1", port: int = 0) -> int:
        """Serve smoothed plain NMEA on ``host:port``; returns the bound port."""
        loop = asyncio.get_running_loop()
        listener = await loop.create_server(
            lambda: _NmeaClient(self), host, port, backlog=self._backlog(), reuse_address=True
        )
        return self._add_listener(listener)

    async def start_listeners(
        self,
        *,
        tcp: Sequence[tuple[str, int]] = (("127.0.0.1", DEFAULT_PORT),),
        unix: Sequence[str | os.PathLike[str]] = (),
        nmea_tcp: Sequence[tuple[str, int]] = (),
        activated: Sequence[ActivatedSocket] | None = None,
    ) -> list[str]:
        """Open the listeners; returns a description of each, for logs and ``STATUS=``.

        When systemd passed sockets (``activated``, default: read from the environment with
        :func:`~.socket_activation.listen_sockets`) only those are used: sockets named
        ``nmea`` (``FileDescriptorName=nmea``) serve plain NMEA, all others gpsd JSON.
        Otherwise the configured ``tcp``/``unix``/``nmea_tcp`` addresses are bound.
        """
        sockets = listen_sockets() if activated is None else list(activated)
        described: list[str] = []
        if sockets:
            for item in sockets:
                await self.adopt_listener(item.sock, nmea=item.name == NMEA_FD_NAME)
                described.append(f"{item.name}:{item.sock.getsockname()!r}")
            return described
        for host, port in tcp:
            bound = await self.listen_tcp(host, port)
            described.append(f"gpsd-json:{host}:{bound}")
        for path in unix:
            await self.listen_unix(path)
            described.append(f"gpsd-json:{os.fspath(path)}")
        for host, port in nmea_tcp:
            bound = await self.listen_nmea_tcp(host, port)
            described.append(f"nmea:{host}:{bound}")
        return described

    def _backlog(self) -> int:
        return max(128, self.max_clients)

    def _add_listener(self, listener: asyncio.Server) -> int:
        self._listeners.append(listener)
        port = 0
        for sock in listener.sockets:
            address = sock.getsockname()
            log.info("listening on %s", address)
            if isinstance(address, tuple):
                port = int(address[1])
        return port

    async def close(self) -> None:
        """Stop listening, close every client and remove the Unix sockets we created."""
        for listener in self._listeners:
            listener.close()
        for peer in [*self._clients, *self._nmea_clients]:
            if peer.transport is not None:
                peer.transport.close()
        self._clients.clear()
        self._nmea_clients.clear()
        for listener in self._listeners:
            await listener.wait_closed()
        self._listeners.clear()
        for path in self._own_unix_paths:
            with contextlib.suppress(FileNotFoundError):
                if stat.S_ISSOCK(path.lstat().st_mode):
                    path.unlink()
        self._own_unix_paths.clear()

    # -- client bookkeeping ------------------------------------------------------------------

    def _admit(self, peer: _Peer) -> bool:
        self.counters.connections += 1
        if len(self._clients) + len(self._nmea_clients) >= self.max_clients:
            self.counters.refused_full += 1
            log.warning("refusing client %s: %d clients connected", peer.name, self.max_clients)
            return False
        if isinstance(peer, _GpsdClient):
            self._clients.add(peer)
        elif isinstance(peer, _NmeaClient):
            self._nmea_clients.add(peer)
        log.debug("client %s connected", peer.name)
        return True

    def _forget(self, peer: _Peer) -> None:
        if isinstance(peer, _GpsdClient):
            self._clients.discard(peer)
        elif isinstance(peer, _NmeaClient):
            self._nmea_clients.discard(peer)

    @property
    def client_count(self) -> int:
        """gpsd-protocol clients connected now."""
        return len(self._clients)

    @property
    def json_watcher_count(self) -> int:
        """Clients watching with ``json`` on."""
        return sum(1 for c in self._clients if c.streams_json)

    @property
    def nmea_client_count(self) -> int:
        """Clients of the plain-NMEA listeners."""
        return len(self._nmea_clients)

    # -- reports built from state ----------------------------------------------------------------

    def devices_report(self) -> _Report:
        """The DEVICES object for every known device."""
        return gpsd_json.devices_object(list(self.devices.values()))

    def poll_report(self, policy: WatchPolicy) -> _Report:
        """The POLL object from the cached reports of the devices ``policy`` admits."""

        def cached(cache: dict[str, _Report]) -> list[_Report]:
            return [obj for path, obj in cache.items() if policy.wants_device(path or None)]

        tpvs = cached(self._last_tpv)
        active = sum(1 for t in tpvs if isinstance(t.get("mode"), int) and t["mode"] != 0)
        return gpsd_json.poll_object(
            time_s=time.time(),
            tpvs=tpvs,
            gsts=cached(self._last_gst),
            skies=cached(self._last_sky),
            active=active,
        )

    # -- publisher ---------------------------------------------------------------------------------

    def _to_json_watchers(self, obj: _Report, *, extension: bool = False) -> None:
        path = obj.get("device")
        device = path if isinstance(path, str) else None
        data: bytes | None = None  # encoded once, and only when someone is watching
        for client in list(self._clients):
            if (
                client.streams_json
                and client.policy.wants_device(device)
                and (client.policy.markovgps or not extension)
            ):
                if data is None:
                    data = gpsd_json.encode_line(obj)
                client.send(data)

    @staticmethod
    def _cache_key(obj: _Report) -> str:
        path = obj.get("device")
        return path if isinstance(path, str) else ""

    def publish_tpv(self, tpv: _Report) -> None:
        """Cache and send a TPV (a :func:`gpsd_json.tpv_object` dict)."""
        self._last_tpv[self._cache_key(tpv)] = tpv
        self._to_json_watchers(tpv)

    def publish_gst(self, gst: _Report, *, extension: bool = False) -> None:
        """Cache and send a GST. ``extension=True`` marks one gpsd would not send (the
        filter's own figures, not the receiver's): clients that switched the extension off
        (``?WATCH={"markovgps":false}``, a plain gpsd stream) do not get it."""
        self._last_gst[self._cache_key(gst)] = gst
        self._to_json_watchers(gst, extension=extension)

    def publish_sky(self, sky: _Report) -> None:
        """Cache and send a SKY."""
        self._last_sky[self._cache_key(sky)] = sky
        self._to_json_watchers(sky)

    def publish_extension(self, obj: _Report) -> None:
        """Send a MARKOVGPS object to JSON watchers that did not switch it off."""
        self._to_json_watchers(obj, extension=True)

    def publish_nmea(self, sentence: bytes, device: str | None = None) -> None:
        """Pass one received NMEA sentence (with its line ending) to nmea/raw watchers."""
        for client in list(self._clients):
            if client.streams_nmea and client.policy.wants_device(device):
                client.send(sentence)

    def publish_raw(self, packet: bytes, device: str | None = None) -> None:
        """Pass one binary packet, exactly as received, to ``raw:2`` (super-raw) watchers."""
        for client in list(self._clients):
            if (
                client.policy.enable
                and client.policy.raw >= 2
                and client.policy.wants_device(device)
            ):
                client.send(packet)

    def publish_smoothed_nmea(self, sentences: bytes) -> None:
        """Send NMEA sentences (CR LF terminated) to the plain-NMEA listeners' clients."""
        for client in list(self._nmea_clients):
            client.send(sentences)

    def device_changed(self, device: _Report, *, activated: bool) -> None:
        """Record ``device`` (a :func:`gpsd_json.device_object`) and notify JSON watchers.

        When ``activated`` is false the device is kept in DEVICES without ``activated``, the
        watchers get ``{"class":"DEVICE","path":...,"activated":0}`` and a TPV with mode 1
        (no fix), which also replaces the device's cached TPV.
        """
        path = device.get("path")
        if not isinstance(path, str) or not path:
            raise ValueError("device object without a path")
        if activated:
            self.devices[path] = device
            self._to_json_watchers(device)
            return
        self.devices[path] = {k: v for k, v in device.items() if k != "activated"}
        self._to_json_watchers(gpsd_json.device_object(path, deactivated=True))
        self.publish_tpv(gpsd_json.tpv_no_fix(path))
