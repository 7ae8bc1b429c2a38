"""The recording format: round trip, torn tails at every offset, corruption, rotation, and
a recorder process killed with SIGKILL (or stopped with SIGTERM) mid-recording."""

from __future__ import annotations

import os
import random
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from markovgps.core.errors import ProtocolError
from markovgps.drivers.recording import (
    Recorder,
    RecordingReader,
    RecordingWriter,
    read_recording,
)
from markovgps.drivers.sources import Chunk

DEADLINE_S = 15.0


def _chunks(seed: int, count: int) -> list[Chunk]:
    rng = random.Random(seed)
    t0 = 1_584_538_099.6
    return [
        Chunk(rng.randbytes(rng.randint(0, 40)), t0 + 0.1 * k + rng.random() * 0.01)
        for k in range(count)
    ]


def _write(path: Path, chunks: list[Chunk], device: str = "serial:/dev/ttyUSB0") -> None:
    writer = RecordingWriter(path, device, live=True)
    for chunk in chunks:
        writer.write(chunk)
    writer.close()


def test_round_trip_keeps_bytes_and_times(tmp_path: Path) -> None:
    chunks = _chunks(1, 50)
    path = tmp_path / "a.mgrec"
    _write(path, chunks)
    header, got = read_recording(path)
    assert header is not None and header.device == "serial:/dev/ttyUSB0" and header.live
    assert got == chunks  # times survive exactly (f64)
    with pytest.raises(FileExistsError):
        RecordingWriter(path, "x", live=True)  # never overwrites


def test_every_truncation_recovers_everything_before_the_tear(tmp_path: Path) -> None:
    chunks = _chunks(2, 6)
    full = tmp_path / "full.mgrec"
    _write(full, chunks)
    data = full.read_bytes()
    header_len = data.index(b"\n") + 1
    ends = []  # file offsets at which each record ends
    pos = header_len
    for c in chunks:
        pos += 2 + 4 + 8 + len(c.data) + 4
        ends.append(pos)
    assert ends[-1] == len(data)
    cut_path = tmp_path / "cut.mgrec"
    for cut in range(len(data) + 1):
        cut_path.write_bytes(data[:cut])
        reader = RecordingReader.open(cut_path)
        got = list(reader)
        reader.close()
        complete = sum(1 for end in ends if end <= cut)
        assert got == chunks[:complete], f"cut at {cut}"
        assert (reader.header is None) == (cut < header_len)
        last_end = ends[complete - 1] if complete else (header_len if cut >= header_len else 0)
        assert reader.torn_bytes == cut - last_end


def test_corrupt_record_is_skipped_and_reading_resumes(tmp_path: Path) -> None:
    chunks = [Chunk(b"$GPGGA,%d*00\r\n" % k, 100.0 + k) for k in range(10)]
    path = tmp_path / "c.mgrec"
    _write(path, chunks)
    data = bytearray(path.read_bytes())
    data[data.index(b"$GPGGA,4*") + 3] ^= 0xFF  # one flipped byte in record 4
    path.write_bytes(bytes(data))
    reader = RecordingReader.open(path)
    got = list(reader)
    reader.close()
    assert got == chunks[:4] + chunks[5:]
    assert reader.skipped_bytes == 2 + 4 + 8 + len(chunks[4].data) + 4
    assert reader.torn_bytes == 0


def test_not_a_recording_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "x.log"
    path.write_bytes(b"$GPGGA,1*00\r\n")
    with pytest.raises(ProtocolError):
        RecordingReader.open(path)


def test_rotation_by_size_and_by_time(tmp_path: Path) -> None:
    chunks = [Chunk(bytes(100), 1000.0 + k) for k in range(20)]
    by_size = Recorder(tmp_path / "s.mgrec", "tcp://h:1", max_bytes=600)
    for c in chunks:
        by_size.write(c)
    by_size.close()
    assert len(by_size.files) > 3
    assert all(p.stat().st_size <= 600 for p in by_size.files)
    replayed = [c for p in by_size.files for c in read_recording(p)[1]]
    assert replayed == chunks
    assert [read_recording(p)[0].part for p in by_size.files] == list(  # type: ignore[union-attr]
        range(len(by_size.files))
    )
    by_time = Recorder(tmp_path / "t.mgrec", "tcp://h:1", max_age_s=5.0)
    for c in chunks:
        by_time.write(c)
    by_time.close()
    assert [p.name for p in by_time.files] == [f"t.{k:04d}.mgrec" for k in range(4)]
    assert [len(read_recording(p)[1]) for p in by_time.files] == [5, 5, 5, 5]


class Feeder:
    """A loopback TCP 'receiver' that streams numbered sentences until told to stop."""

    def __init__(self) -> None:
        self.listener = socket.create_server(("127.0.0.1", 0))
        self.listener.settimeout(DEADLINE_S)
        self.port = self.listener.getsockname()[1]
        self.stop = threading.Event()
        self.sent = bytearray()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        conn, _ = self.listener.accept()
        with conn:
            k = 0
            while not self.stop.is_set():
                line = b"$GPTXT,01,01,02,sentence %06d*00\r\n" % k
                try:
                    conn.sendall(line)
                except OSError:
                    return
                self.sent += line
                k += 1
                time.sleep(0.002)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(DEADLINE_S)
        self.listener.close()


def _start_recorder(out: Path, port: int) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        [sys.executable, "-m", "markovgps.daemon.commands.cli", "record", f"tcp://127.0.0.1:{port}",
         "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )  # fmt: skip


def _wait_for_size(path: Path, size: int) -> None:
    end_s = time.monotonic() + DEADLINE_S
    while time.monotonic() < end_s:
        if path.exists() and path.stat().st_size >= size:
            return
        time.sleep(0.02)
    raise AssertionError(f"{path} did not reach {size} bytes")


@pytest.mark.parametrize("signum", [signal.SIGKILL, signal.SIGTERM, signal.SIGINT])
def test_recorder_process_stopped_by_signal_leaves_a_replayable_file(
    tmp_path: Path, signum: int
) -> None:
    feeder = Feeder()
    out = tmp_path / "session.mgrec"
    proc = _start_recorder(out, feeder.port)
    try:
        _wait_for_size(out, 20_000)
        os.kill(proc.pid, signum)
        _, stderr = proc.communicate(timeout=DEADLINE_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        feeder.close()
    if signum == signal.SIGKILL:
        assert proc.returncode == -signal.SIGKILL
    else:
        assert proc.returncode == 0, stderr.decode()
        assert b"recorded" in stderr
    header, chunks = read_recording(out)
    assert header is not None and header.device == f"tcp://127.0.0.1:{feeder.port}"
    got = b"".join(c.data for c in chunks)
    assert len(got) >= 10_000  # 20 kB of file, 18 bytes of framing per ~37-byte chunk
    assert bytes(feeder.sent).startswith(got)  # everything recorded, in order, no gaps
    times = [c.rx_time_s for c in chunks]
    assert times == sorted(times)
    reader = RecordingReader.open(out)
    list(reader)
    reader.close()
    if signum != signal.SIGKILL:
        assert reader.torn_bytes == 0  # a clean stop leaves no torn tail
