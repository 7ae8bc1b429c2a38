"""Shared test fixtures.

Test data come from one folder holding ``gpsd/`` (gpsd's regression logs) and ``real/``
(real receivers' recordings): ``../shared/testdata`` beside the checkout, or the folder that
``MARKOVGPS_TESTDATA`` names. Every test reads it through :func:`testdata` (or the fixtures
built on it), read-only and in place. Tests that need a system program skip with a
visible reason when it is missing, except under CI (``CI=true``), where a
missing program is a failure.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import shutil
import socket
import threading
from pathlib import Path
from typing import Self

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
UNDER_CI = os.environ.get("CI", "").lower() == "true"


TESTDATA_ENV = "MARKOVGPS_TESTDATA"


def testdata_root() -> Path:
    """The folder holding ``gpsd/`` and ``real/``: ``$MARKOVGPS_TESTDATA``, else
    ``../shared/testdata`` relative to the repository's root."""
    override = os.environ.get(TESTDATA_ENV)
    if override:
        return Path(override).expanduser()
    return REPO_ROOT.parent / "shared" / "testdata"


def testdata(*parts: str) -> Path:
    """The test data file or folder ``parts`` under :func:`testdata_root`.

    Skips the calling test when it is missing (fails under CI), naming the path and the
    variable that moves it.
    """
    path = testdata_root().joinpath(*parts)
    require(path.exists(), f"test data not found at {path} (set {TESTDATA_ENV})")
    return path


# helpers, not tests: a module that imports them would otherwise collect them as tests
testdata_root.__test__ = False  # type: ignore[attr-defined]
testdata.__test__ = False  # type: ignore[attr-defined]


def require(condition: bool, reason: str) -> None:
    """Skip the calling test unless ``condition``; under CI, fail instead."""
    if condition:
        return
    if UNDER_CI:
        pytest.fail(f"required under CI: {reason}")
    pytest.skip(reason)


def require_program(name: str) -> str:
    """Path of the program ``name``; skips (or fails under CI) when it is not installed."""
    path = shutil.which(name)
    require(path is not None, f"{name} is not installed (Debian package needed)")
    assert path is not None
    return path


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


class StepClock:
    """A pacing clock (drivers.sources.base.Clock) that moves only when waited on and
    records every wait: pacing and back-off tests need no real sleeping."""

    def __init__(self) -> None:
        self.now = 0.0
        self.waits: list[float] = []

    def now_s(self) -> float:
        return self.now

    def wait_s(self, duration_s: float) -> bool:
        self.waits.append(duration_s)
        self.now += duration_s
        return False

    def interrupt(self) -> None:
        pass

    def reset(self) -> None:
        pass


class PublishingServer:
    """A GpsdServer on loopback in a thread of its own, publishing every ``period_s``.

    Subclasses bind their listeners in :meth:`start` (setting ``self.port``) and publish one
    round in :meth:`publish`; the context manager starts and stops the thread.
    """

    period_s = 0.1

    def __init__(self) -> None:
        self.port = 0
        self.published = 0
        self._ready = threading.Event()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._thread = threading.Thread(target=lambda: asyncio.run(self._main()), daemon=True)

    def __enter__(self) -> Self:
        self._thread.start()
        assert self._ready.wait(10.0)
        return self

    def __exit__(self, *exc: object) -> None:
        assert self._loop is not None and self._stop is not None
        self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(10.0)

    async def start(self, server: object) -> None:
        raise NotImplementedError

    def publish(self, server: object) -> None:
        raise NotImplementedError

    async def _main(self) -> None:
        from markovgps.daemon.service.server import GpsdServer

        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        server = GpsdServer()
        await self.start(server)
        self._ready.set()
        while not self._stop.is_set():
            self.publish(server)
            self.published += 1
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._stop.wait(), self.period_s)
        await server.close()


@pytest.fixture(scope="session")
def gpsd_testdata() -> Path:
    """The folder of gpsd's recorded sessions (nmea/ and trimble/, each .log with its .chk)."""
    return testdata("gpsd")


@pytest.fixture(scope="session")
def real_testdata() -> Path:
    """The folder of real receivers' recordings (see its README.md)."""
    return testdata("real")
