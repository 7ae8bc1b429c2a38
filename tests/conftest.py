"""Shared test fixtures.

Recorded sessions come from ``../shared/testdata/gpsd`` beside the checkout
(``MARKOVGPS_TESTDATA`` overrides). Tests that need a system program skip with a
visible reason when it is missing, except under CI (``CI=true``), where a
missing program is a failure.
"""

from __future__ import annotations

import os
import shutil
import socket
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
UNDER_CI = os.environ.get("CI", "").lower() == "true"


def _testdata_root() -> Path:
    override = os.environ.get("MARKOVGPS_TESTDATA")
    if override:
        return Path(override)
    return REPO_ROOT.parent / "shared" / "testdata" / "gpsd"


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


@pytest.fixture(scope="session")
def gpsd_testdata() -> Path:
    """The folder of gpsd's recorded sessions (nmea/ and trimble/, each .log with its .chk)."""
    root = _testdata_root()
    require(root.is_dir(), f"gpsd test data not found at {root}")
    return root
