"""systemd's readiness protocol (sd_notify) and the watchdog ping, with the standard library.

Messages go as one datagram to the AF_UNIX socket named by ``$NOTIFY_SOCKET`` (a path, or an
abstract name written with a leading ``@``). Without ``$NOTIFY_SOCKET`` (not started by systemd)
every call is a no-op that returns False. Send ``READY=1`` only once the listeners exist and the
device is open (or its first attempt failed, for hot-plug setups), and ``STOPPING=1`` when
shutting down, as chrony does.

The watchdog (``WatchdogSec=`` in the unit) is served by :func:`watchdog_loop`: it pings at half
of ``$WATCHDOG_USEC`` from the event loop, so a wedged loop (or a pipeline that reports itself
stuck through ``is_alive``) gets the service restarted. A missing receiver is not a reason to
stop pinging; report it with ``STATUS=`` instead.
"""

from __future__ import annotations

import asyncio
import logging
import os
import socket
from collections.abc import Callable, Mapping

log = logging.getLogger(__name__)


def _address(environ: Mapping[str, str]) -> str | None:
    address = environ.get("NOTIFY_SOCKET", "")
    if not address:
        return None
    if address.startswith("@"):
        return "\0" + address[1:]
    if address.startswith("/"):
        return address
    log.warning("ignoring NOTIFY_SOCKET %r: neither a path nor an abstract name", address)
    return None


def notify(*fields: str, environ: Mapping[str, str] | None = None) -> bool:
    """Send ``fields`` (``"READY=1"``, ``"STATUS=..."``) as one message; True when sent."""
    address = _address(os.environ if environ is None else environ)
    if address is None:
        return False
    message = "\n".join(fields).encode("utf-8")
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC) as sock:
            sock.connect(address)
            sock.sendall(message)
    except OSError as err:
        log.warning("sd_notify to %r failed: %s", address, err)
        return False
    return True


def ready(status: str | None = None) -> bool:
    """``READY=1`` (and ``STATUS=`` when given)."""
    return notify("READY=1", *([f"STATUS={status}"] if status else []))


def status(text: str) -> bool:
    """``STATUS=text``: one line shown by ``systemctl status``."""
    return notify(f"STATUS={text}")


def stopping() -> bool:
    """``STOPPING=1``."""
    return notify("STOPPING=1")


def watchdog_ping() -> bool:
    """``WATCHDOG=1``."""
    return notify("WATCHDOG=1")


def watchdog_period_s(environ: Mapping[str, str] | None = None) -> float | None:
    """The watchdog timeout (s) systemd expects us to honour, or None when there is none.

    ``$WATCHDOG_PID``, when set, must be our pid (the variable may have been inherited).
    """
    env = os.environ if environ is None else environ
    pid = env.get("WATCHDOG_PID")
    if pid and pid != str(os.getpid()):
        return None
    try:
        usec = int(env.get("WATCHDOG_USEC", ""))
    except ValueError:
        return None
    return usec / 1e6 if usec > 0 else None


async def watchdog_loop(
    is_alive: Callable[[], bool] | None = None,
    *,
    period_s: float | None = None,
    environ: Mapping[str, str] | None = None,
) -> None:
    """Ping the watchdog at half its period until cancelled; returns at once without one.

    ``is_alive`` (when given) is asked before each ping; a False answer skips that ping, so a
    stuck pipeline gets the service restarted.
    """
    period = watchdog_period_s(environ) if period_s is None else period_s
    if period is None:
        return
    while True:
        if is_alive is None or is_alive():
            notify("WATCHDOG=1", environ=environ)
        else:
            log.error("not pinging the watchdog: the pipeline reports itself stuck")
        await asyncio.sleep(period / 2.0)
