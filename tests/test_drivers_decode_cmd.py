"""``markovgps decode``: one TPV per epoch, receiver values only, through the real CLI."""

from __future__ import annotations

import calendar
import functools
import json
import logging
import operator
from datetime import date
from pathlib import Path

import pytest

from markovgps.daemon.commands.cli import main
from markovgps.daemon.service.gpsd_json import Z95_1D
from markovgps.drivers.gpsd_log import parse_gpsd_log
from markovgps.drivers.recording import RecordingWriter
from markovgps.drivers.sources import open_source
from markovgps.drivers.sources.base import Chunk
from markovgps.drivers.sources.replay import ReplaySource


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
        # altHAE from the receiver's MSL and separation, magvar and magtrack from its RMC
        for member in ("mode", "status", "lat", "lon", "altMSL", "altHAE", "track", "magvar",
                       "magtrack"):  # fmt: skip
            assert tpv.get(member) == theirs.get(member), member
        assert "eph" not in tpv and "ept" not in tpv  # gpsd's DOP model and constant


def test_decode_reads_tsip_and_prints_gst(
    capsys: pytest.CaptureFixture[str], gpsd_testdata: Path
) -> None:
    objects = run_decode(capsys, gpsd_testdata / "trimble" / "trimble-smt-360.log")
    assert [o["class"] for o in objects].count("TPV") == 59
    objects = run_decode(capsys, gpsd_testdata / "nmea" / "gr8013-w.log")
    gst = [o for o in objects if o["class"] == "GST"]
    assert gst and gst[0]["rms"] == 46.0


def test_decode_prints_skies_and_the_receivers_gst_figures(
    capsys: pytest.CaptureFixture[str], gpsd_testdata: Path
) -> None:
    objects = run_decode(capsys, gpsd_testdata / "nmea" / "polarx2.log")
    classes = [o["class"] for o in objects]
    assert classes.count("SKY") >= 5  # one per complete GSV set
    first = objects[0]
    gst = objects[classes.index("GST")]
    assert first["class"] == "TPV" and gst["time"] == first["time"]
    # 1.96 sigma from the printed GST (%.3f): within 1.96 * 0.0005 + 0.0005 m
    assert first["epx"] == pytest.approx(Z95_1D * float(str(gst["lon"])), abs=1.5e-3)
    assert first["epy"] == pytest.approx(Z95_1D * float(str(gst["lat"])), abs=1.5e-3)
    assert "eph" in first  # from the GST's covariance


def test_a_date_header_with_one_digit_month_and_day(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    # "# Date: 2020-2-1": the session's day for the decoder (century, GPS week rollover) and
    # for a replay's synthetic receive times, without a warning
    body = b"GPRMC,112257.00,A,3844.24011,N,00908.43828,W,0.1,339.1,010220,5.6,E,A"
    checksum = functools.reduce(operator.xor, body, 0)
    log = tmp_path / "short-date.log"
    log.write_bytes(b"# Date: 2020-2-1\n$" + body + b"*%02X\r\n" % checksum)
    assert parse_gpsd_log(log.read_bytes()).date_hint == date(2020, 2, 1)
    with caplog.at_level(logging.WARNING), open_source(f"replay:{log}?speed=inf") as source:
        assert isinstance(source, ReplaySource) and source.date_hint == date(2020, 2, 1)
        chunk = source.read(1.0)
    assert chunk is not None and chunk.rx_time_s >= calendar.timegm((2020, 2, 1, 0, 0, 0))
    assert not caplog.records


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
