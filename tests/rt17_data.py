"""Where the real Trimble RT17 recordings are (``real/trimble-rt17`` of the shared test data).

``MARKOVGPS_TESTDATA`` names the gpsd/ folder today and may name its parent later; both
are looked in. Tests skip (fail under CI) when the folder is missing.
"""

from __future__ import annotations

from pathlib import Path

from conftest import _testdata_root, require


def rt17_file(name: str) -> Path:
    """The path of ``real/trimble-rt17/<name>``; skips the test when it is missing."""
    root = _testdata_root()
    for folder in (root / "real", root.parent / "real"):
        path = folder / "trimble-rt17" / name
        if path.is_file():
            return path
    require(False, f"RT17 test data {name} not found under {root} or its parent")
    raise AssertionError  # unreachable: require skipped or failed
