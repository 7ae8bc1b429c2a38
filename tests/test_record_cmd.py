"""``markovgps record`` on a device that is not there, and its flags' names."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

DEADLINE_S = 30.0


def _record(tmp_path: Path, *flags: str) -> tuple[subprocess.CompletedProcess[str], float]:
    missing = tmp_path / "ttyMISSING"
    start = time.monotonic()
    done = subprocess.run(
        [sys.executable, "-m", "markovgps.daemon.commands.cli", "record",
         f"serial:{missing}", "--out", str(tmp_path / "s.rec"), *flags],
        check=False, capture_output=True, text=True, timeout=DEADLINE_S,
    )  # fmt: skip
    return done, time.monotonic() - start


@pytest.mark.parametrize("flag", ["--duration-s", "--duration"])
def test_a_missing_device_is_a_warning_then_an_error_when_nothing_came(
    tmp_path: Path, flag: str
) -> None:
    done, elapsed_s = _record(tmp_path, flag, "1.5")
    lines = done.stderr.splitlines()
    first = next(line for line in lines if "unavailable" in line)
    assert " WARNING " in first and "ttyMISSING" in first
    retries = [line for line in lines if "unavailable" in line][1:]
    assert retries and all(" INFO " in line for line in retries)  # one warning, not one a try
    assert done.returncode == 1
    assert "nothing recorded" in lines[-1]
    # the 1.5 s count from the start, not from the device's arrival: the process ends
    # after them (plus its start-up, a few seconds at most on a loaded machine)
    assert 1.5 <= elapsed_s < 1.5 + 10.0


def test_the_rotation_flag_takes_seconds_under_both_names(tmp_path: Path) -> None:
    for name in ("--max-duration-s", "--max-seconds"):
        done, _ = _record(tmp_path, name, "60", "--duration-s", "0.2")
        assert "unrecognized" not in done.stderr and done.returncode == 1
