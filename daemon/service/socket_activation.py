"""Listening sockets handed over by systemd socket activation (``LISTEN_FDS``).

systemd passes ``LISTEN_FDS`` descriptors starting at 3, names them in ``LISTEN_FDNAMES``
(``FileDescriptorName=`` in the .socket unit, colon separated) and sets ``LISTEN_PID`` to the
pid they are meant for. Each descriptor is checked (a socket, a stream socket, listening)
before use; anything else is logged and closed. The variables are removed afterwards so that
children do not pick them up.
"""

from __future__ import annotations

import logging
import os
import socket
import stat
from collections.abc import MutableMapping
from dataclasses import dataclass

log = logging.getLogger(__name__)

SD_LISTEN_FDS_START = 3


@dataclass(frozen=True, slots=True)
class ActivatedSocket:
    """One inherited listening socket and its ``FileDescriptorName=`` (``"unknown"`` if unset)."""

    name: str
    sock: socket.socket


def _checked(fd: int) -> socket.socket | None:
    try:
        if not stat.S_ISSOCK(os.fstat(fd).st_mode):
            log.warning("LISTEN_FDS descriptor %d is not a socket; ignored", fd)
            return None
        sock = socket.socket(fileno=fd)
    except OSError as err:
        log.warning("LISTEN_FDS descriptor %d unusable: %s", fd, err)
        return None
    if sock.type != socket.SOCK_STREAM or not sock.getsockopt(
        socket.SOL_SOCKET, socket.SO_ACCEPTCONN
    ):
        log.warning("LISTEN_FDS descriptor %d is not a listening stream socket; ignored", fd)
        sock.close()
        return None
    os.set_inheritable(fd, False)
    sock.setblocking(False)
    return sock


def listen_sockets(
    environ: MutableMapping[str, str] | None = None, *, unset_environment: bool = True
) -> list[ActivatedSocket]:
    """The listening sockets systemd passed to this process ([] when none were)."""
    env = os.environ if environ is None else environ
    try:
        pid = int(env.get("LISTEN_PID", ""))
        count = int(env.get("LISTEN_FDS", ""))
    except ValueError:
        return []
    names = env.get("LISTEN_FDNAMES", "").split(":")
    if unset_environment:
        for key in ("LISTEN_PID", "LISTEN_FDS", "LISTEN_FDNAMES"):
            env.pop(key, None)
    if pid != os.getpid() or count <= 0:
        return []
    result = []
    for index in range(count):
        sock = _checked(SD_LISTEN_FDS_START + index)
        if sock is not None:
            name = names[index] if index < len(names) and names[index] else "unknown"
            result.append(ActivatedSocket(name, sock))
    return result
