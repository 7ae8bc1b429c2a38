"""``calibrate --write-config``: the written file configures the daemon without edits;
``calibrate`` also reads a device URI (here the sim: receiver and a replay)."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
from gm_series import gm1_series, gm_series, static_session, write_session_csv

from markovgps.daemon.commands import cli
from markovgps.daemon.commands.calibrate import command as calibrate_cmd
from markovgps.daemon.config import (
    DEFAULTS,
    MOTION_PRESETS,
    ErrorSource,
    MotionModel,
    load_config,
)


@pytest.fixture(scope="module")
def session_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("cal") / "static.csv"
    params = ((0.01, 1.5), (0.012, 1.2), (0.008, 3.0))  # a modern receiver
    times, enu = static_session(np.random.default_rng(77), 8 * 3600, params)
    write_session_csv(str(path), times, enu)
    return path


def test_written_config_loads_and_carries_the_fit(session_csv: Path, tmp_path: Path) -> None:
    out = tmp_path / "calibrated.toml"
    status = cli.main(["calibrate", str(session_csv), "--write-config", str(out), "--json"])
    assert status == 0
    cfg = load_config(out)
    err = cfg.filter.error
    assert err.source is ErrorSource.CALIBRATED
    assert cfg.motion.model is MotionModel.QUASI_STATIC and cfg.motion.alpha_per_s == 0.05
    for axis, (beta, sigma_u) in zip((err.east, err.north, err.up), ((0.01, 1.5), (0.012, 1.2),
                                     (0.008, 3.0)), strict=True):  # fmt: skip
        assert abs(axis.beta_per_s / beta - 1.0) < 0.35
        assert abs(axis.sigma_u_m / sigma_u - 1.0) < 0.25
    # the daemon accepts it as it is
    res = subprocess.run(
        [sys.executable, "-m", "markovgps.daemon.commands.cli", "check-config", str(out)],
        capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr


def test_motion_choice_and_ecef_refusal(session_csv: Path, tmp_path: Path) -> None:
    out = tmp_path / "vehicle.toml"
    assert cli.main(["calibrate", str(session_csv), "--write-config", str(out),
                     "--motion", "vehicle"]) == 0  # fmt: skip
    assert load_config(out).motion.model is MotionModel.VEHICLE
    assert cli.main(["calibrate", str(session_csv), "--frame", "ecef",
                     "--write-config", str(tmp_path / "x.toml")]) == 1  # fmt: skip
    assert not (tmp_path / "x.toml").exists()


def test_calibrate_reads_a_device_uri(capsys: pytest.CaptureFixture[str]) -> None:
    # the simulated receiver as fast as it goes for a few seconds, read through its NMEA
    status = cli.main(["calibrate", "sim:?seed=8&speed=inf", "--duration-s", "6", "--json"])
    out, err = capsys.readouterr()
    assert status == 0, err
    assert '"epochs"' in out and '"east"' in out


# -- issue 11: what --write-config writes, and what calibrate reads -----------------------------


@pytest.fixture(scope="module")
def short_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two hours of a modern receiver: enough for every fit, quick to calibrate."""
    path = tmp_path_factory.mktemp("cal") / "short.csv"
    params = ((0.01, 1.5), (0.012, 1.2), (0.008, 3.0))
    times, enu = static_session(np.random.default_rng(78), 2 * 3600, params)
    write_session_csv(str(path), times, enu)
    return path


def test_write_config_writes_the_device_uri_it_read(tmp_path: Path) -> None:
    out = tmp_path / "sim.toml"
    uri = "sim:?seed=8&speed=inf"
    status = cli.main(["calibrate", uri, "--duration-s", "6", "--write-config", str(out)])
    assert status == 0
    assert load_config(out).device.uri == uri


def test_write_config_from_a_file_leaves_a_commented_choice(
    short_csv: Path, tmp_path: Path
) -> None:
    out = tmp_path / "file.toml"
    assert cli.main(["calibrate", str(short_csv), "--write-config", str(out)]) == 0
    text = out.read_text()
    device = text[text.index("[device]") : text.index("[listen]")]
    assert str(short_csv.resolve()) in device
    assert "# uri = " in device
    # no uri is set: nothing pretends to be the calibrated receiver
    assert not any(line.startswith("uri =") for line in device.splitlines())
    assert load_config(out).device.uri == DEFAULTS.device.uri


def test_write_config_refuses_to_replace_a_file_without_force(
    short_csv: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "kept.toml"
    out.write_text("# mine\n")
    status = cli.main(["calibrate", str(short_csv), "--write-config", str(out)])
    _, err = capsys.readouterr()
    assert status == 1 and "--force" in err and str(out) in err
    assert out.read_text() == "# mine\n"
    assert cli.main(["calibrate", str(short_csv), "--write-config", str(out), "--force"]) == 0
    assert load_config(out).filter.error.source is ErrorSource.CALIBRATED


def test_write_config_names_a_preset_motion_alone(short_csv: Path, tmp_path: Path) -> None:
    """Editing the model's name in the written file must take effect (issue 9's trap)."""
    out = tmp_path / "motion.toml"
    assert cli.main(["calibrate", str(short_csv), "--write-config", str(out)]) == 0
    motion = tomllib.loads(out.read_text())["motion"]
    assert motion == {"model": "quasi-static"}
    edited = tmp_path / "edited.toml"
    edited.write_text(out.read_text().replace('model = "quasi-static"', 'model = "static"'))
    assert load_config(edited).motion == MOTION_PRESETS[MotionModel.STATIC]


def test_calibrate_reads_a_replay_export(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    export = tmp_path / "replay.csv"
    status = cli.main(
        ["replay", "sim:?seed=3&motion=static", "--max-epochs", "1500", "--out", str(export)]
    )
    assert status == 0
    capsys.readouterr()
    fixes = calibrate_cmd.load_fixes(str(export))
    with export.open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert len(fixes) == len(rows) == 1500
    assert fixes[9] == tuple(
        float(rows[9][k]) for k in ("time_s", "raw_lat_deg", "raw_lon_deg", "raw_alt_m")
    )
    assert cli.main(["calibrate", str(export), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["epochs"] == 1500


def test_a_csv_without_the_columns_says_which_it_expects(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    odd = tmp_path / "odd.csv"
    odd.write_text("t,latitude,longitude,height\n1,2,3,4\n")
    assert cli.main(["calibrate", str(odd)]) == 1
    err = capsys.readouterr().err
    assert "time_s, lat_deg, lon_deg, alt_m" in err and "raw_lat_deg" in err
    assert "latitude" in err


def test_max_order_alone_sets_the_pole_order(
    short_csv: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli.main(["calibrate", str(short_csv), "--max-order", "3", "--json"]) == 0
    east = json.loads(capsys.readouterr().out)["axes"]["east"]
    assert len(east["ar3_poles"]) == 3 and len(east["ar"]) == 3


def test_a_short_log_names_the_flag_to_change(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "brief.csv"
    times, enu = static_session(np.random.default_rng(5), 200, ((0.1, 1.0),) * 3)
    write_session_csv(str(path), times, enu)
    assert cli.main(["calibrate", str(path)]) == 1
    err = capsys.readouterr().err
    assert "AR fits up to order 20" in err and "lower --max-order (now 20)" in err
    assert "Traceback" not in err


def test_an_undetermined_interval_prints_as_such() -> None:
    assert calibrate_cmd._fmt_ci((0.0, 721484040190211.375), 5) == "not determined"
    assert calibrate_cmd._fmt_ci((0.001, 0.05), 5) == "[0.00100, 0.05000]"
    assert calibrate_cmd._fmt_ci((0.001, 0.2), 5) == "not determined"  # a factor 200


def test_write_config_carries_the_multi_scale_components(tmp_path: Path) -> None:
    """Slow GM2 + fast GM1 + white noise: the fast keys are written, and sigma_p_m is the
    fitted white noise or the step floor, whichever is larger."""
    n = 8 * 3600
    rng = np.random.default_rng(12)
    enu = np.column_stack(
        [
            gm_series(rng, n, 1e-3, 1.5, white_sigma_m=0.2) + gm1_series(rng, n, 60.0, 0.5)
            for _ in range(3)
        ]
    )
    session = tmp_path / "multi.csv"
    write_session_csv(str(session), 1.7e9 + np.arange(n, dtype=np.float64), enu)
    out = tmp_path / "multi.toml"
    assert cli.main(["calibrate", str(session), "--write-config", str(out), "--json"]) == 0
    cfg = load_config(out)
    for axis, white in zip(cfg.filter.error.axes, cfg.measurement.sigma_p_m, strict=True):
        assert axis.has_fast and axis.fast_order == 1
        assert axis.fast_tau_s is not None and 30.0 < axis.fast_tau_s < 120.0
        assert axis.fast_sigma_m is not None and 0.35 < axis.fast_sigma_m < 0.7
        assert 0.15 < white < 0.25  # the white noise of 0.2 m (well above the step floor)
