"""Session files as users have them: gzip-compressed, rotated into parts, or empty of epochs.

``decode``, ``replay`` and ``calibrate`` read a ``.gz`` as it is (the real recordings in the
test data are gzip, read in place); a rotated recording's parts replay as one session; a file
that gives no epoch is an error on stderr with a non-zero status.
"""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import pytest

from markovgps.core.errors import EndOfSourceError
from markovgps.daemon.commands.cli import main
from markovgps.drivers.recording import Recorder
from markovgps.drivers.sources import open_source
from markovgps.drivers.sources.base import ByteSource

F9K = ("f9k-span-drive", "MTV.Local1.ublox-F9K.20200206-181434.nmea.gz")
SIM = "sim:?seed=4&speed=inf"


def _summary(out: str) -> dict[str, str]:
    return dict(line.partition(": ")[::2] for line in out.splitlines())


# sentence -> (field of the time, field of the validity, the values that mean a fix)
_TIME_AND_VALIDITY = {"GGA": (1, 6, "12345678"), "RMC": (1, 2, "A"), "GLL": (5, 6, "A")}


def _fix_times(path: Path) -> list[str]:
    """The distinct times (hhmmss) of the GGA (quality > 0), RMC and GLL (status A)
    sentences, read with Python's gzip alone, in order."""
    times: list[str] = []
    with gzip.open(path, "rt", encoding="ascii", errors="replace") as text:
        for line in text:
            fields = line.split(",")
            at, flag, valid = _TIME_AND_VALIDITY.get(fields[0][-3:], (0, 0, ""))
            ok = valid and len(fields) > flag and fields[flag][:1] and fields[flag][0] in valid
            if ok and fields[at][:6] not in times[-3:]:
                times.append(fields[at][:6])
    return times


def test_decode_reads_a_gz_file_in_place(
    capsys: pytest.CaptureFixture[str], real_testdata: Path
) -> None:
    path = real_testdata.joinpath(*F9K)
    assert main(["decode", str(path)]) == 0
    tpvs = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    tpvs = [t for t in tpvs if t["class"] == "TPV" and t.get("mode", 0) >= 2]
    expected = _fix_times(path)
    assert len(expected) > 1000
    # every fix the file holds, bar the few whose sentences fail their checksum
    assert 0.98 * len(expected) <= len(tpvs) <= len(expected)
    hhmmss = f"{expected[0][:2]}:{expected[0][2:4]}:{expected[0][4:6]}"
    assert tpvs[0]["time"][11:19] == hhmmss


def test_replay_and_calibrate_read_a_gz_file(
    capsys: pytest.CaptureFixture[str], real_testdata: Path
) -> None:
    path = str(real_testdata.joinpath(*F9K))
    assert main(["replay", path, "--max-epochs", "300"]) == 0
    assert _summary(capsys.readouterr().out)["epochs"] == "300"
    status = main(["calibrate", path, "--json", "--max-order", "3", "--pole-order", "3"])
    out = capsys.readouterr().out
    assert status == 0, out
    assert json.loads(out)["epochs"] > 1000


@pytest.mark.parametrize("command", ["decode", "replay", "calibrate"])
def test_a_file_without_an_epoch_is_an_error(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, command: str
) -> None:
    for name, body in (("noise.bin", bytes(range(256)) * 40), ("empty.nmea.gz", b"")):
        path = tmp_path / name
        path.write_bytes(gzip.compress(body) if name.endswith(".gz") else body)
        status = main([command, str(path)])
        err = capsys.readouterr().err
        assert status != 0, (command, name)
        assert str(path) in err and "no " in err, err


def _sim_chunks(count: int) -> list[tuple[bytes, float]]:
    source = open_source(SIM)
    assert isinstance(source, ByteSource)
    chunks: list[tuple[bytes, float]] = []
    with source:
        while len(chunks) < count:
            chunk = source.read(1.0)
            if chunk is not None:
                chunks.append((chunk.data, chunk.rx_time_s))
    return chunks


def test_a_rotated_recording_replays_as_one_session(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    from markovgps.drivers.sources.base import Chunk

    whole = Recorder(tmp_path / "whole.rec", SIM, False)
    parts = Recorder(tmp_path / "s.rec", SIM, False, 8192)
    for data, rx_time_s in _sim_chunks(400):
        whole.write(Chunk(data, rx_time_s))
        parts.write(Chunk(data, rx_time_s))
    whole.close()
    parts.close()
    assert len(parts.files) >= 3
    assert main(["replay", str(tmp_path / "whole.rec")]) == 0
    one = _summary(capsys.readouterr().out)
    assert main(["replay", *map(str, parts.files)]) == 0
    listed = _summary(capsys.readouterr().out)
    assert main(["replay", str(tmp_path / "s.*.rec")]) == 0
    globbed = _summary(capsys.readouterr().out)
    del one["session"], listed["session"], globbed["session"]
    assert int(one["epochs"]) > 300
    assert listed == one and globbed == one
    # only recordings join: a plain file among the parts is refused, with its name
    plain = tmp_path / "plain.nmea"
    plain.write_bytes(b"$GPGGA,\r\n")
    assert main(["replay", str(parts.files[0]), str(plain)]) == 2
    assert "plain.nmea" in capsys.readouterr().err


def test_a_truncated_gz_replays_up_to_its_tear(tmp_path: Path) -> None:
    whole = gzip.compress(b"".join(data for data, _ in _sim_chunks(200)))
    path = tmp_path / "torn.nmea.gz"
    path.write_bytes(whole[: len(whole) // 2])
    source = open_source(f"replay:{path}?speed=inf")
    assert isinstance(source, ByteSource)
    got = 0
    with source, pytest.raises(EndOfSourceError):
        while True:
            chunk = source.read(1.0)
            got += len(chunk.data) if chunk else 0
    assert got > 0
