"""``markovgps calibrate``: reading a session, the table, --json, --plots (daemon/)."""

from __future__ import annotations

import io
import json
import math
import os
import sys
from pathlib import Path

import numpy as np
import pytest
from gm_series import MARKER, TABLE2, static_session, write_session_csv

from markovgps.core.calibration import calibrate_session, error_series
from markovgps.core.frames import LocalFrame
from markovgps.daemon.commands import cli
from markovgps.daemon.commands.calibrate import command as calibrate_cmd
from markovgps.daemon.commands.calibrate import plots as calibration_plots

HOURS = 6


@pytest.fixture(scope="module")
def session_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("cal") / "static.csv"
    times, enu = static_session(np.random.default_rng(40), HOURS * 3600)
    write_session_csv(str(path), times, enu)
    return path


@pytest.fixture(scope="module")
def other_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("cal") / "other.csv"
    params = ((0.02, 20.0), (0.03, 15.0), (0.025, 30.0))
    times, enu = static_session(np.random.default_rng(41), HOURS * 3600, params)
    write_session_csv(str(path), times, enu)
    return path


def run_cli(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    status = cli.main(["calibrate", *args])
    out, err = capsys.readouterr()
    return status, out, err


def test_json_report(session_csv: Path, capsys: pytest.CaptureFixture[str]) -> None:
    status, out, _ = run_cli([str(session_csv), "--json"], capsys)
    assert status == 0
    report = json.loads(out)
    assert report["epochs"] == HOURS * 3600
    assert report["duration_s"] == pytest.approx(HOURS * 3600 - 1, abs=1e-3)
    assert report["frame"] == "enu"
    ref = report["reference"]
    offset = LocalFrame(*MARKER).to_enu(ref["lat_deg"], ref["lon_deg"], ref["alt_m"])
    assert np.all(np.abs(offset) < 60.0)  # the mean of the fixes, near the marker
    assert list(report["axes"]) == ["east", "north", "up"]
    for (beta, sigma_u), axis in zip(TABLE2, report["axes"].values(), strict=True):
        assert abs(axis["beta_per_s"] / beta - 1.0) < 0.3
        assert abs(axis["sigma_u_m"] / sigma_u - 1.0) < 0.2
        lo, hi = axis["beta_ci_per_s"]
        assert lo < axis["beta_per_s"] < hi and axis["ci_level"] == 0.95
        lo, hi = axis["sigma_u_ci_m"]
        assert lo < axis["sigma_u_m"] < hi
        assert axis["tau_star_s"] * axis["beta_per_s"] == pytest.approx(2.146, rel=0.2)
        assert axis["sigma_w"] == pytest.approx(
            2 * axis["beta_per_s"] ** 1.5 * axis["sigma_u_m"], rel=1e-9
        )
        assert 0.3 < axis["white_sigma_m"] < 1.2
        assert [row["order"] for row in axis["ar"]] == list(range(1, 21))
        assert all(
            set(row) == {"order", "fpe", "aic", "residual_var_m2"} and row["fpe"] > 0
            for row in axis["ar"]
        )
        assert axis["fpe_knee_order"] == 2
        assert 1 <= axis["aic_min_order"] <= 20
        assert len(axis["ar10_poles"]) == 10 and len(axis["ar10_dominant"]) == 2
        moduli = [math.hypot(*p) for p in axis["ar10_poles"]]
        assert max(moduli) < 1.0
        assert math.hypot(*axis["ar10_dominant"][0]) == pytest.approx(max(moduli))


def test_ecef_frame_and_paper_literal_ar_period(
    session_csv: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    status, out, _ = run_cli(
        [str(session_csv), "--json", "--frame", "ecef", "--ar-period-s", "1"], capsys
    )
    assert status == 0
    report = json.loads(out)
    assert report["frame"] == "ecef" and list(report["axes"]) == ["x", "y", "z"]
    assert all(axis["ar_period_s"] == 1.0 for axis in report["axes"].values())


def test_table_matches_the_computation(
    session_csv: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    status, out, _ = run_cli([str(session_csv)], capsys)
    assert status == 0
    fixes = calibrate_cmd.load_fixes(str(session_csv))
    times, lats, lons, alts = (np.array(c) for c in zip(*fixes, strict=True))
    result = calibrate_session(error_series(times, lats, lons, alts))
    for axis in result.axes:
        row = next(line for line in out.splitlines() if line.startswith(axis.name + " "))
        assert f"{axis.gm.beta_per_s:.5f}" in row and f"{axis.gm.sigma_u_m:.3f}" in row


def test_bad_rows_are_skipped_and_missing_files_fail(
    tmp_path: Path, session_csv: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    lines = session_csv.read_text().splitlines()
    broken = tmp_path / "broken.csv"
    broken.write_text("\n".join([*lines[:5000], "garbage,,x", "1,2", "# comment", *lines[5000:]]))
    fixes = calibrate_cmd.load_fixes(str(broken))
    assert len(fixes) == HOURS * 3600
    status, _, err = run_cli([str(tmp_path / "absent.csv")], capsys)
    assert status == 1 and "not a file" in err


def test_plots_are_drawn_from_the_data(
    session_csv: Path, other_csv: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    mpl_image = pytest.importorskip("matplotlib.image")
    pixels = []
    for csv_path, out_dir in ((session_csv, tmp_path / "a"), (other_csv, tmp_path / "b")):
        status, _, _ = run_cli([str(csv_path), "--plots", str(out_dir)], capsys)
        assert status == 0
        names = sorted(p.name for p in out_dir.iterdir())
        assert names == [
            "autocorrelation.png",
            "error_series.png",
            "order_selection.png",
            "poles.png",
        ]
        pixels.append({name: mpl_image.imread(out_dir / name) for name in names})
    for name, image in pixels[0].items():
        other = pixels[1][name]
        assert image.shape[0] > 100 and image.shape[1] > 100
        assert image.shape != other.shape or not np.array_equal(image, other), name


def test_figures_plot_the_fitted_numbers(session_csv: Path) -> None:
    pytest.importorskip("matplotlib")
    fixes = calibrate_cmd.load_fixes(str(session_csv))
    times, lats, lons, alts = (np.array(c) for c in zip(*fixes, strict=True))
    result = calibrate_session(error_series(times, lats, lons, alts))
    fig = calibration_plots.order_selection_figure(result.axes)
    fpe_panel, aic_panel, var_panel = fig.axes
    for i, axis in enumerate(result.axes):
        assert np.allclose(fpe_panel.lines[2 * i].get_ydata(), axis.ar.fpe_m2)
        assert np.allclose(aic_panel.lines[2 * i].get_ydata(), axis.ar.aic)
        assert np.allclose(var_panel.lines[i].get_ydata(), axis.ar.residual_var_m2)
    poles = calibration_plots.poles_figure(result.axes).axes[0]
    circle = poles.lines[0]
    assert np.allclose(np.hypot(circle.get_xdata(), circle.get_ydata()), 1.0)
    for i, axis in enumerate(result.axes):
        assert np.allclose(poles.lines[1 + 2 * i].get_xdata(), axis.poles.real)
        assert np.allclose(poles.lines[2 + 2 * i].get_ydata(), axis.dominant.imag)
    acf = calibration_plots.autocorrelation_figure(result.axes).axes[0]
    by_label = {line.get_label(): line for line in acf.lines}
    for axis in result.axes:
        sample, model = by_label[f"{axis.name} sample"], by_label[f"{axis.name} fit"]
        assert np.allclose(sample.get_ydata(), axis.autocov.acov_m2)
        assert model.get_ydata()[0] == pytest.approx(axis.gm.sigma_u_m**2)
    series = calibration_plots.error_series_figure(result.errors)
    for i, panel in enumerate(series.axes):
        assert np.allclose(panel.lines[0].get_ydata(), result.errors.grid.values[:, i])


def test_missing_matplotlib_names_the_extra(
    session_csv: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setitem(sys.modules, "matplotlib.figure", None)
    status, _, err = run_cli([str(session_csv), "--plots", str(tmp_path)], capsys)
    assert status == 1 and "pip install 'markovgps[plots]'" in err


def test_progress_only_on_a_terminal() -> None:
    quiet = io.StringIO()
    calibrate_cmd._Progress(quiet).show("axis east")
    assert quiet.getvalue() == ""
    leader, follower = os.openpty()
    try:
        with os.fdopen(follower, "w", closefd=False) as tty:
            progress = calibrate_cmd._Progress(tty)
            progress.show("axis east (1/3)")
            progress.done()
        assert b"axis east (1/3)" in os.read(leader, 4096)
    finally:
        os.close(leader)
        os.close(follower)


def _nmea(body: str) -> str:
    checksum = 0
    for char in body:
        checksum ^= ord(char)
    return f"${body}*{checksum:02X}\r\n"


def _ddmm(value: float, width: int, hemispheres: str) -> str:
    deg = int(abs(value))
    minutes = (abs(value) - deg) * 60.0
    return f"{deg:0{width}d}{minutes:08.5f},{hemispheres[0] if value >= 0 else hemispheres[1]}"


def test_receiver_log_goes_through_the_stream_decoder(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    epochs = 3 * 3600
    _, enu = static_session(np.random.default_rng(42), epochs, white_sigma_m=(0.3, 0.3, 0.3))
    lat, lon, alt = LocalFrame(*MARKER).to_geodetic(enu[:, 0], enu[:, 1], enu[:, 2])
    lines = []
    for i in range(epochs):
        stamp = f"{i // 3600:02d}{i // 60 % 60:02d}{i % 60:02d}.00"
        where = f"{_ddmm(lat[i], 2, 'NS')},{_ddmm(lon[i], 3, 'EW')}"
        lines.append(_nmea(f"GPRMC,{stamp},A,{where},0.0,0.0,131226,,,A"))
        lines.append(_nmea(f"GPGGA,{stamp},{where},1,08,0.9,{alt[i] + 10.0:.3f},M,-10.0,M,,"))
    log_path = tmp_path / "static.nmea"
    log_path.write_text("".join(lines))
    fixes = calibrate_cmd.load_fixes(str(log_path))
    assert len(fixes) == epochs
    assert fixes[1][0] - fixes[0][0] == 1.0
    assert fixes[7][1] == pytest.approx(lat[7], abs=1e-6)
    assert fixes[7][3] == pytest.approx(alt[7], abs=2e-3)  # msl + geoid separation
    status, out, _ = run_cli([str(log_path), "--json"], capsys)
    assert status == 0 and json.loads(out)["epochs"] == epochs
