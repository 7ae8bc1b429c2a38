"""Where the real Trimble RT17 recordings are (``real/trimble-rt17`` of the shared test data,
found through :func:`conftest.testdata`). Tests skip (fail under CI) when it is missing."""

from __future__ import annotations

from pathlib import Path

from conftest import testdata


def rt17_file(name: str) -> Path:
    """The path of ``real/trimble-rt17/<name>``; skips the test when it is missing."""
    return testdata("real", "trimble-rt17", name)
