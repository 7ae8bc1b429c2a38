"""Progress on stderr: a percentage and ETA where the size is known, counts and rate where
it is not, only on a terminal; replay and record through a real pseudo-terminal."""

from __future__ import annotations

import io
import os
import pty
import re
import subprocess
import sys
from pathlib import Path

from markovgps.daemon.commands.progress import Progress
from markovgps.drivers.recording import Recorder
from markovgps.drivers.sources import open_source
from markovgps.drivers.sources.base import ByteSource

DEADLINE_S = 120.0


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


class _Clock:
    def __init__(self) -> None:
        self.now_s = 100.0

    def __call__(self) -> float:
        return self.now_s


def test_known_size_shows_percentage_and_eta_unknown_shows_count_and_rate() -> None:
    out, clock = _Terminal(), _Clock()
    progress = Progress("replay", out, clock=clock)
    clock.now_s += 10.0
    progress.update(250, 0.25)  # a quarter in 10 s: 30 s to go
    assert out.getvalue().endswith("replay:  25% (250 epochs), ETA 0:30")
    clock.now_s += 0.1
    progress.update(260, 0.26)  # within the interval: not rewritten
    assert "260" not in out.getvalue()
    clock.now_s += 9.9
    progress.update(1000)
    assert out.getvalue().endswith("replay: 1000 epochs, 50/s")
    progress.done()
    assert out.getvalue().endswith("\r\x1b[K")


def test_nothing_is_written_when_stderr_is_not_a_terminal() -> None:
    out = io.StringIO()
    progress = Progress("replay", out)
    assert list(progress.track(range(5), lambda: 0.5)) == [0, 1, 2, 3, 4]
    progress.show("stage")
    assert out.getvalue() == ""


def _on_a_pty(argv: list[str]) -> tuple[int, str]:
    """Run ``markovgps argv`` with stderr on a pseudo-terminal; (status, what it showed)."""
    master, slave = pty.openpty()
    proc = subprocess.Popen(
        [sys.executable, "-m", "markovgps.daemon.commands.cli", "--log-level", "warning", *argv],
        stdout=subprocess.DEVNULL, stderr=slave, stdin=subprocess.DEVNULL,
    )  # fmt: skip
    os.close(slave)
    shown = bytearray()
    while True:
        try:
            data = os.read(master, 4096)
        except OSError:  # EIO: the child closed its end
            break
        if not data:
            break
        shown += data
    os.close(master)
    return proc.wait(DEADLINE_S), shown.decode("utf-8", "replace")


def test_replay_and_record_show_progress_on_a_terminal(tmp_path: Path) -> None:
    source = open_source("sim:?seed=6&speed=inf")
    assert isinstance(source, ByteSource)
    recorder = Recorder(tmp_path / "s.rec", "sim:", False)
    with source:
        while recorder.chunks < 3000:
            chunk = source.read(1.0)
            if chunk is not None:
                recorder.write(chunk)
    recorder.close()
    status, shown = _on_a_pty(["replay", str(tmp_path / "s.rec")])
    assert status == 0
    assert re.search(r"replay: +\d+% \(\d+ epochs\), ETA \d+:\d\d", shown), shown
    status, shown = _on_a_pty(
        ["record", "sim:?seed=6&speed=inf", "--out", str(tmp_path / "r.rec"), "--duration-s", "2"]
    )
    assert status == 0
    assert re.search(r"record: +\d+% \(\d+ bytes\), ETA \d+:\d\d, \d+ chunks", shown), shown
