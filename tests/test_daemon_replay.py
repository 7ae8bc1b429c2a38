"""``markovgps replay``: the daemon's filter over recorded and simulated sessions, offline."""

from __future__ import annotations

import csv
import io
import json
import math
import os
import pty
import re
import select
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from markovgps.core.frames import LocalFrame
from markovgps.daemon.commands.cli import main
from markovgps.daemon.commands.progress import Progress
from markovgps.daemon.commands.replay.command import _row_time
from markovgps.daemon.commands.replay.session import ReplayRow, SessionReplay
from markovgps.daemon.commands.replay.smoother import segments, smooth_steps
from markovgps.daemon.config import DEFAULTS
from markovgps.daemon.tracking.build import filter_from_config
from markovgps.daemon.tracking.session import session_uri
from markovgps.drivers.recording import RecordingWriter
from markovgps.drivers.sources import open_source
from markovgps.drivers.sources.base import Chunk
from markovgps.drivers.sources.sim import SIM_ERROR

GPX = "{http://www.topografix.com/GPX/1/1}"
STATIC_LOG = ("nmea", "skytraq-dgps.log")  # 96 one-second DGPS fixes of a fixed antenna, GST
SIM = "sim:?seed=3&speed=inf"


def replay(capsys: pytest.CaptureFixture[str], *argv: str) -> dict[str, str]:
    """Run the CLI; its summary as {name: value}."""
    assert main(["replay", *argv]) == 0
    summary: dict[str, str] = {}
    for line in capsys.readouterr().out.splitlines():
        name, _, value = line.partition(": ")
        summary[name] = value
    return summary


def decoded_tpvs(capsys: pytest.CaptureFixture[str], log: Path) -> list[dict[str, Any]]:
    assert main(["decode", str(log)]) == 0
    objects = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    return [o for o in objects if o["class"] == "TPV"]


def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def number(text: str) -> float | None:
    return float(text) if text else None


def test_each_format_has_one_row_per_decoded_epoch(
    capsys: pytest.CaptureFixture[str], gpsd_testdata: Path, tmp_path: Path
) -> None:
    log = gpsd_testdata.joinpath(*STATIC_LOG)
    epochs = len(decoded_tpvs(capsys, log))
    assert epochs > 90
    summary = replay(capsys, str(log), "--out", str(tmp_path / "s.csv"))
    assert summary["epochs"] == str(epochs)
    rows = read_csv(tmp_path / "s.csv")
    assert len(rows) == epochs
    assert list(rows[0])[:3] == ["time_iso", "time_s", "mode"]
    assert "smooth_lat_deg" not in rows[0]

    replay(capsys, str(log), "--out", str(tmp_path / "s.jsonl"))
    objects = [json.loads(line) for line in (tmp_path / "s.jsonl").read_text().splitlines()]
    assert len(objects) == epochs
    assert [o["lat_deg"] for o in objects] == [number(r["lat_deg"]) for r in rows]

    replay(capsys, str(log), "--smooth", "--out", str(tmp_path / "s.gpx"))
    points = ET.parse(tmp_path / "s.gpx").getroot().findall(f"{GPX}trk/{GPX}trkseg/{GPX}trkpt")
    # every epoch is served but the start's, withheld until the next fix confirms it
    assert not rows[0]["lat_deg"] and all(r["lat_deg"] for r in rows[1:])
    assert len(points) == sum(1 for r in rows if r["lat_deg"]) == epochs - 1
    replay(capsys, str(log), "--smooth", "--out", str(tmp_path / "smooth.csv"))
    smoothed = [r for r in read_csv(tmp_path / "smooth.csv") if r["smooth_lat_deg"]]
    for point, row in zip(points, smoothed, strict=True):  # the GPX track is the smoothed one
        assert float(point.attrib["lat"]) == pytest.approx(float(row["smooth_lat_deg"]), abs=1e-9)
        assert point.findtext(f"{GPX}time") == row["time_iso"]
    # without --out only the summary is printed
    assert set(replay(capsys, str(log))) >= {"epochs", "gated", "gaps", "raw_std_m (east north up)"}


@pytest.mark.parametrize(
    "name", [STATIC_LOG, ("nmea", "rx210.log"), ("trimble", "trimble-smt-360.log")]
)
def test_raw_columns_are_what_decode_reports(
    capsys: pytest.CaptureFixture[str],
    gpsd_testdata: Path,
    tmp_path: Path,
    name: tuple[str, str],
) -> None:
    log = gpsd_testdata.joinpath(*name)
    tpvs = decoded_tpvs(capsys, log)
    replay(capsys, str(log), "--out", str(tmp_path / "s.csv"))
    rows = read_csv(tmp_path / "s.csv")
    assert len(rows) == len(tpvs)
    fixes = 0
    for tpv, row in zip(tpvs, rows, strict=True):
        assert row["time_iso"] == tpv.get("time", "")
        assert int(row["mode"]) == tpv["mode"]
        if int(row["mode"]) < 2 or "lat" not in tpv:
            assert row["raw_lat_deg"] == row["lat_deg"] == ""
            continue
        fixes += 1
        # decode prints gpsd's 9 decimals of a degree and 4 of a metre
        assert float(row["raw_lat_deg"]) == pytest.approx(tpv["lat"], abs=6e-10)
        assert float(row["raw_lon_deg"]) == pytest.approx(tpv["lon"], abs=6e-10)
        hae, msl, sep = tpv.get("altHAE"), tpv.get("altMSL"), tpv.get("geoidSep")
        height = hae if hae is not None else None if msl is None else msl + (sep or 0.0)
        assert number(row["raw_alt_m"]) == pytest.approx(height, abs=6e-5)
    assert fixes > 0


def test_filtered_sigma_shrinks_on_a_static_log(
    capsys: pytest.CaptureFixture[str], gpsd_testdata: Path, tmp_path: Path
) -> None:
    replay(capsys, str(gpsd_testdata.joinpath(*STATIC_LOG)), "--out", str(tmp_path / "s.csv"))
    rows = read_csv(tmp_path / "s.csv")
    assert rows[0]["filtered"] == "0"  # the start's fix, withheld until the next confirms it
    rows = rows[1:]
    assert all(r["filtered"] == "1" for r in rows)
    # a fixed antenna's fixes only add information: the served sigma falls (by how much in
    # 96 s depends on the error's correlation time: little for the default's 36 minutes)
    quarter = len(rows) // 4
    for axis in ("sigma_e_m", "sigma_n_m", "sigma_u_m"):
        sigma = [float(r[axis]) for r in rows]
        assert np.mean(sigma[-quarter:]) < np.mean(sigma[:quarter]), axis
        assert sigma[-1] < sigma[0]


def _rms_errors(objects: list[dict[str, float]], prefix: str) -> tuple[float, float]:
    """RMS horizontal and vertical error against the truth (m), in ENU at each true point."""
    horizontal, vertical = [], []
    for o in objects:
        frame = LocalFrame(o["true_lat_deg"], o["true_lon_deg"], o["true_alt_m"])
        e, n, u = frame.to_enu(o[f"{prefix}lat_deg"], o[f"{prefix}lon_deg"], o[f"{prefix}alt_m"])
        horizontal.append(float(e) ** 2 + float(n) ** 2)
        vertical.append(float(u) ** 2)
    return math.sqrt(np.mean(horizontal)), math.sqrt(np.mean(vertical))


def test_smoothing_a_long_simulated_session_beats_filtering(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    # the model-matched case, where the smoother is the optimum: the filter's error model is
    # the simulated receiver's (SIM_ERROR: one GM2 per axis, no fast part)
    cfg = tmp_path / "matched.toml"
    cfg.write_text(
        "".join(
            f"[filter.error.{axis}]\nbeta_per_s = {e.beta_per_s!r}\nsigma_u_m = {e.sigma_u_m!r}\n"
            "fast_sigma_m = 0.0\n"
            for axis, e in zip(("east", "north", "up"), SIM_ERROR, strict=True)
        ),
        encoding="utf-8",
    )
    out = tmp_path / "sim.jsonl"
    summary = replay(
        capsys, SIM, "--max-epochs", "3600", "--smooth", "--out", str(out), "--config", str(cfg)
    )
    objects = [json.loads(line) for line in out.read_text().splitlines()]
    assert len(objects) == 3600 and summary["epochs"] == "3600"
    assert objects[0]["lat_deg"] is None  # the start's fix, withheld until the next confirms it
    objects = objects[1:]
    assert all(o["true_lat_deg"] is not None and o["smooth_lat_deg"] is not None for o in objects)
    raw = _rms_errors(objects, "raw_")
    filtered = _rms_errors(objects, "")
    smoothed = _rms_errors(objects, "smooth_")
    assert smoothed[0] < 0.9 * filtered[0] < 0.9 * raw[0]
    # vertically the sim gives no Doppler (RMC has no climb) and the antenna stands still:
    # neither output may be worse than raw. (Smoothed <= filtered holds in expectation only:
    # a still antenna's smoothed error is one draw of the final estimate's error, shared by
    # every epoch, sigma ~1 m here, against a filtered error averaged over the session.)
    assert max(smoothed[1], filtered[1]) <= 1.05 * raw[1]
    # the summary's running figures agree with these
    for name, figures in (("raw", raw), ("filtered", filtered), ("smoothed", smoothed)):
        shown = [float(v) for v in summary[f"{name}_error_rms_m (horizontal vertical)"].split()]
        assert shown == pytest.approx(figures, abs=2e-3)
    # and so do its spreads (std of the east/north/up coordinates about their mean)
    lat, lon, alt = (np.array([o[k] for o in objects]) for k in ("lat_deg", "lon_deg", "alt_m"))
    enu = np.column_stack(LocalFrame(lat[0], lon[0], alt[0]).to_enu(lat, lon, alt))
    shown = [float(v) for v in summary["filtered_std_m (east north up)"].split()]
    assert shown == pytest.approx(enu.std(axis=0), abs=2e-3)


def test_the_smoothers_forward_pass_is_the_online_filter() -> None:
    """The recorded (dt, z, R) are what the daemon's filter used: re-running them through the
    gain schedule gives the filter's own fixes; the smoother's sigma is never larger."""
    fix_filter = filter_from_config(DEFAULTS)
    session = SessionReplay(
        open_source(session_uri("sim:?seed=5&motion=static")),
        fix_filter,
        max_epochs=900,
        record_steps=True,
    )
    session.open()
    rows: list[ReplayRow] = list(session.rows())
    assert len(rows) == 900 and len(segments(session.steps)) == 1
    result = smooth_steps(fix_filter.design, session.steps)
    assert not rows[0].filtered  # the start's fix, withheld until the next confirms it
    frame = LocalFrame(rows[1].lat_deg, rows[1].lon_deg, rows[1].alt_m)  # type: ignore[arg-type]
    for row, k in zip(rows[1:], session.row_steps[1:], strict=True):
        assert k is not None
        filtered = np.array(frame.to_enu(row.lat_deg, row.lon_deg, row.alt_m))  # type: ignore[arg-type]
        forward = np.array(frame.to_enu(*result.forward[k]))
        assert np.abs(forward - filtered).max() < 1e-3
        sigma = (row.sigma_e_m, row.sigma_n_m, row.sigma_u_m)
        assert np.all(result.sigma_m[k] <= np.array(sigma) * (1 + 1e-9))
    assert result.smoothed[-1] == pytest.approx(result.forward[-1], abs=1e-12)


def test_a_recording_replays_like_the_log(
    capsys: pytest.CaptureFixture[str], gpsd_testdata: Path, tmp_path: Path
) -> None:
    log = gpsd_testdata.joinpath(*STATIC_LOG)
    body = log.read_bytes()
    body = body[body.index(b"$") :]
    recording = tmp_path / "session.mgr"
    writer = RecordingWriter(recording, "/dev/ttyUSB0", live=True)
    for i in range(0, len(body), 80):
        writer.write(Chunk(body[i : i + 80], 1_460_064_680.0 + i / 480))
    writer.close()
    replay(capsys, str(log), "--out", str(tmp_path / "log.csv"))
    replay(capsys, f"replay:{recording}", "--out", str(tmp_path / "rec.csv"))
    from_log, from_recording = read_csv(tmp_path / "log.csv"), read_csv(tmp_path / "rec.csv")
    assert len(from_log) == len(from_recording) > 90
    for a, b in zip(from_log, from_recording, strict=True):
        assert (a["time_iso"], a["raw_lat_deg"], a["lat_deg"]) == (
            b["time_iso"],
            b["raw_lat_deg"],
            b["lat_deg"],
        )


def test_errors_name_the_problem(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    missing = tmp_path / "absent.log"
    assert main(["replay", str(missing)]) == 2
    err = capsys.readouterr().err
    assert "absent.log" in err and "no such file" in err
    assert main(["replay", f"replay:{missing}"]) == 2
    err = capsys.readouterr().err
    assert "absent.log" in err and "No such file" in err
    assert main(["replay", SIM]) == 2
    assert "--max-epochs" in capsys.readouterr().err
    assert main(["replay", SIM, "--max-epochs", "5", "--out", str(tmp_path / "x.kml")]) == 2
    assert ".gpx" in capsys.readouterr().err and not (tmp_path / "x.kml").exists()
    assert main(["replay", SIM, "--max-epochs", "5", "--out", str(tmp_path / "no/dir.csv")]) == 2
    assert "dir.csv" in capsys.readouterr().err


def test_progress_is_shown_on_a_terminal_only() -> None:
    rows = [ReplayRow(float(t), 3, True, False, 1.0, 2.0, 3.0, 1.0, 2.0, 3.0) for t in range(3)]
    silent = Progress("replay", io.StringIO())  # not a tty
    assert list(silent.track(rows, detail=_row_time)) == rows
    master, slave = pty.openpty()
    try:
        with open(slave, "w", closefd=False) as stream:
            assert list(Progress("replay", stream).track(rows, detail=_row_time)) == rows
        shown = ""
        while not shown.endswith("\r\x1b[K") or len(shown) < 10:  # the pty may split writes
            ready, _, _ = select.select([master], [], [], 5.0)
            assert ready, shown
            shown += os.read(master, 4096).decode()
    finally:
        os.close(master)
        os.close(slave)
    assert re.search(r"replay: 1 epochs, \d+/s, 1970-01-01T00:00:00.000Z", shown)
    assert shown.endswith("\r\x1b[K")


def test_smoothing_stores_per_axis_not_the_banks_matrices() -> None:
    """The smoother's memory per epoch is what it needs for one axis of n states at a time
    (Phi, P(k|k-1), P(k|k), C, Ps: five n x n, K: n x 2, three states of n, in float64),
    not the bank's N x N matrices (N = 3 n: nine times as much per matrix)."""
    import tracemalloc

    from markovgps.core import riccati
    from markovgps.daemon.tracking.fix import FilterStep

    fix_filter = filter_from_config(DEFAULTS)
    design = fix_filter.design
    n = design.n_per_axis
    frame = LocalFrame(45.0, 7.0, 300.0)
    rng = np.random.default_rng(11)
    count = 12 * riccati._RUN_CHUNK  # many chunks of the closed form: its temporaries amortise
    walk = np.cumsum(rng.normal(0.0, 0.05, (count, 3)), axis=0) + rng.normal(0.0, 1.0, (count, 3))
    r = np.array([1.0, 0.01, 1.0, 0.01, 4.0, 0.04])
    steps = [
        FilterStep(1.0, np.array([e, 0.0, nn, 0.0, u, math.nan]), r, True, k == 0, frame)
        for k, (e, nn, u) in enumerate(walk)
    ]
    tracemalloc.start()
    try:
        result = smooth_steps(design, steps)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert np.isfinite(result.smoothed).all()
    needed = 8 * (5 * n * n + 2 * n + 3 * n)  # bytes per epoch, one axis at a time
    assert peak / count < 1.5 * needed < 8 * 5 * (3 * n) ** 2
