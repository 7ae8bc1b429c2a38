"""The configured listeners: which must exist, which may be skipped, and why one cannot be.

The rule (the same for ``run`` and ``check-config``): a listener that comes from the built-in
defaults (``[listen]`` leaves that key out or sets it to the default's value, as the example
file does, and no ``--listen`` replaced it) and cannot be created is skipped, with one
warning naming its address and the reason (the default Unix socket's directory
``/run/markovgps`` exists only under systemd). A listener that the file or
``--listen`` names and that cannot be created is fatal: :class:`ListenError`, whose message
is one line naming the key, the address and the reason; ``run`` exits 78 (EX_CONFIG, which
the systemd units' ``RestartPreventExitStatus=78`` does not restart). No listener at all is
fatal too.
"""

from __future__ import annotations

import errno
import logging
import os
import socket
from dataclasses import dataclass
from pathlib import Path

from markovgps.core.errors import ConfigError
from markovgps.daemon.config import LISTENER_KEYS, ListenConfig, parse_host_port
from markovgps.daemon.service.server import GpsdServer, unix_socket_in_use

log = logging.getLogger(__name__)


class ListenError(ConfigError):
    """A listener that the configuration names cannot be created (or none is left)."""


@dataclass(frozen=True, slots=True)
class ListenerSpec:
    """One listener: ``kind`` is a [listen] key (tcp, unix, nmea_tcp); ``key`` the dotted key
    with its index; ``default``: it comes from the built-in defaults."""

    kind: str
    address: str
    key: str
    default: bool

    @property
    def described(self) -> str:
        """``unix:PATH`` or ``tcp://HOST:PORT`` with its key, for messages."""
        where = f"unix:{self.address}" if self.kind == "unix" else f"tcp://{self.address}"
        origin = "built-in default" if self.default else self.key
        return f"{where} ({origin})"


def listener_specs(listen: ListenConfig) -> list[ListenerSpec]:
    """Every listener of ``listen``, in the order they are opened."""
    return [
        ListenerSpec(kind, address, f"listen.{kind}[{i}]", kind in listen.defaulted)
        for kind in LISTENER_KEYS
        for i, address in enumerate(getattr(listen, kind))
    ]


def _reason(spec: ListenerSpec, exc: OSError) -> str:
    reason = os.strerror(exc.errno) if exc.errno else str(exc)
    if spec.kind == "unix" and exc.errno == errno.ENOENT:
        parent = os.path.dirname(spec.address)
        reason += f" (the directory {parent} does not exist)"
    elif spec.kind == "unix" and exc.errno == errno.EADDRINUSE:
        reason += " (the socket is served by another process)"
    return reason


def probe(spec: ListenerSpec) -> str | None:
    """Why ``spec`` cannot be created now, or None when it can (check-config's view: a TCP
    address is bound and released at once; a Unix socket's directory is checked)."""
    try:
        if spec.kind == "unix":
            path = Path(spec.address)
            if unix_socket_in_use(spec.address):
                raise OSError(errno.EADDRINUSE, os.strerror(errno.EADDRINUSE))
            if not path.parent.is_dir():
                raise FileNotFoundError(errno.ENOENT, os.strerror(errno.ENOENT))
            if not os.access(path.parent, os.W_OK | os.X_OK):
                raise PermissionError(errno.EACCES, os.strerror(errno.EACCES))
            return None
        host, port = parse_host_port(spec.address)
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        with socket.socket(family, socket.SOCK_STREAM) as sock:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.bind((host, port))
    except OSError as exc:
        return _reason(spec, exc)
    return None


def check_listeners(listen: ListenConfig) -> tuple[list[str], str | None]:
    """check-config's verdict: (warnings, the fatal problem or None).

    A default listener that cannot be created is a warning (``run`` skips it); a named one
    is fatal, except when its address is in use: that is the machine's state now, not the
    configuration's (the running daemon, or systemd's markovgps.socket, holds it), so it is
    a warning that says what ``run`` would do.
    """
    warnings: list[str] = []
    usable = 0
    for spec in listener_specs(listen):
        reason = probe(spec)
        if reason is None:
            usable += 1
        elif spec.default:
            warnings.append(f"listener {spec.described} would be skipped: {reason}")
        elif reason.startswith(os.strerror(errno.EADDRINUSE)):
            usable += 1
            warnings.append(
                f"listener {spec.described}: {reason} now; `run` would exit 78 unless it is "
                "freed or systemd passes the socket"
            )
        else:
            return warnings, f"cannot listen on {spec.described}: {reason}"
    if usable == 0:
        return warnings, "no listener left: every listener failed or none is configured"
    return warnings, None


async def open_listeners(server: GpsdServer, listen: ListenConfig) -> list[str]:
    """Open every listener of ``listen`` on ``server`` by the rule of the module docstring;
    returns their descriptions. Raises :class:`ListenError` (the ones opened stay open: the
    caller closes the server)."""
    described: list[str] = []
    for spec in listener_specs(listen):
        try:
            if spec.kind == "unix":
                await server.listen_unix(spec.address)
                described.append(f"gpsd-json:{spec.address}")
                continue
            host, port = parse_host_port(spec.address)
            if spec.kind == "tcp":
                bound = await server.listen_tcp(host, port)
                described.append(f"gpsd-json:{host}:{bound}")
            else:
                bound = await server.listen_nmea_tcp(host, port)
                described.append(f"nmea:{host}:{bound}")
        except OSError as exc:
            if not spec.default:
                reason = _reason(spec, exc)
                raise ListenError(f"cannot listen on {spec.described}: {reason}") from None
            log.warning("listener %s skipped: %s", spec.described, _reason(spec, exc))
    if not described:
        raise ListenError("no listener left: every listener failed or none is configured")
    return described
