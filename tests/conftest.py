"""Shared test fixtures.

Recorded sessions come from ``../shared/testdata/gpsd`` beside the checkout
(``MARKOVGPS_TESTDATA`` overrides). Tests that need a system program skip with a
visible reason when it is missing, except under CI (``CI=true``), where a
missing program is a failure.
"""

from __future__ import annotations

import os
import shutil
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


@pytest.fixture(scope="session")
def gpsd_testdata() -> Path:
    """The folder of gpsd's recorded sessions (nmea/ and trimble/, each .log with its .chk)."""
    root = _testdata_root()
    require(root.is_dir(), f"gpsd test data not found at {root}")
    return root
