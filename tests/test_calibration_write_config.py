"""``calibrate --write-config``: the written file configures the daemon without edits;
``calibrate`` also reads a device URI (here the sim: receiver and a replay)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from gm_series import static_session, write_session_csv

from markovgps.daemon.commands import cli
from markovgps.daemon.config import ErrorSource, MotionModel, load_config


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
