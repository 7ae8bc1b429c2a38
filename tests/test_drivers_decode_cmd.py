"""``markovgps decode``: one TPV per epoch, receiver values only, through the real CLI."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from markovgps.daemon.commands.cli import main
from markovgps.drivers.recording import RecordingWriter
from markovgps.drivers.sources.base import Chunk


def run_decode(capsys: pytest.CaptureFixture[str], path: Path) -> list[dict[str, object]]:
    assert main(["decode", str(path)]) == 0
    return [json.loads(line) for line in capsys.readouterr().out.splitlines()]


def last_tpv_per_time(chk: Path) -> dict[str, dict[str, object]]:
    last: dict[str, dict[str, object]] = {}
    for line in chk.read_text().splitlines():
        if line.startswith('{"class":"TPV"') and '"time"' in line:
            tpv = json.loads(line)
            last[str(tpv["time"])] = tpv
    return last


def test_decode_prints_the_receivers_fixes_as_gpsd_would(
    capsys: pytest.CaptureFixture[str], gpsd_testdata: Path
) -> None:
    log = gpsd_testdata / "trimble" / "nmea-rtk.log"
    objects = run_decode(capsys, log)
    tpvs = [o for o in objects if o["class"] == "TPV"]
    expected = last_tpv_per_time(log.with_name(log.name + ".chk"))
    assert len(tpvs) == len(expected) == 122
    for tpv in tpvs:
        theirs = expected[str(tpv["time"])]
        for member in ("mode", "status", "lat", "lon", "altMSL", "track"):
            assert tpv.get(member) == theirs.get(member), member
        assert "eph" not in tpv and "ept" not in tpv and "magvar" not in tpv
        assert "altHAE" not in tpv  # the receiver sent MSL and separation only


def test_decode_reads_tsip_and_prints_gst(
    capsys: pytest.CaptureFixture[str], gpsd_testdata: Path
) -> None:
    objects = run_decode(capsys, gpsd_testdata / "trimble" / "trimble-smt-360.log")
    assert [o["class"] for o in objects].count("TPV") == 59
    objects = run_decode(capsys, gpsd_testdata / "nmea" / "gr8013-w.log")
    gst = [o for o in objects if o["class"] == "GST"]
    assert gst and gst[0]["rms"] == 46.0


def test_decode_reads_our_recording_format(
    capsys: pytest.CaptureFixture[str], gpsd_testdata: Path, tmp_path: Path
) -> None:
    body = (gpsd_testdata / "nmea" / "mr-350p.log").read_bytes()
    body = body[body.index(b"$") :]
    recording = tmp_path / "session.mgr"
    writer = RecordingWriter(recording, "/dev/ttyUSB0", live=True)
    for i in range(0, len(body), 100):
        writer.write(Chunk(body[i : i + 100], 1_341_378_693.0 + i / 1000))
    writer.close()
    tpvs = [o for o in run_decode(capsys, recording) if o["class"] == "TPV"]
    assert tpvs[-1]["time"] == "2012-07-04T05:11:46.000Z"  # the last GGA of the log


def test_decode_reports_a_missing_file(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert main(["decode", str(tmp_path / "absent.log")]) == 2
    assert "absent.log" in capsys.readouterr().err
