"""The time window of evaluate, replay and calibrate (daemon/tracking/window.py)."""

from __future__ import annotations

import argparse
import calendar
import math
from pathlib import Path

import numpy as np
import pytest

from markovgps.core.errors import ConfigError
from markovgps.daemon.tracking.window import (
    TimeWindow,
    WindowCut,
    add_window_arguments,
    parse_time_bound,
    window_of,
)

DAY0 = calendar.timegm((2019, 1, 10, 0, 0, 0))


@pytest.mark.parametrize(
    ("text", "seconds"),
    [("06:00", 21600.0), ("6:00", 21600.0), ("23:59:59", 86399.0), ("00:00:01.5", 1.5)],
)
def test_times_of_day(text: str, seconds: float) -> None:
    bound = parse_time_bound(text)
    assert bound.time_of_day_s == seconds and bound.posix_s is None
    # resolved on the UTC date of the session's first epoch, whatever its time of day
    assert bound.resolve(DAY0 + 5.0) == DAY0 + seconds
    assert bound.resolve(DAY0 + 86399.0) == DAY0 + seconds


@pytest.mark.parametrize(
    ("text", "posix_s"),
    [
        ("2019-01-10T06:00:00Z", DAY0 + 21600.0),
        ("2019-01-10T06:00:00", DAY0 + 21600.0),
        ("2019-01-10 08:00:00+02:00", DAY0 + 21600.0),
        ("2019-01-10T06:00:00.25+00:00", DAY0 + 21600.25),
    ],
)
def test_iso_times(text: str, posix_s: float) -> None:
    bound = parse_time_bound(text)
    assert bound.posix_s == posix_s and bound.time_of_day_s is None
    assert bound.resolve(0.0) == posix_s


@pytest.mark.parametrize("text", ["24:00", "06:60", "06:00:60", "6", "tomorrow", "", "06:00:"])
def test_bad_bounds(text: str) -> None:
    with pytest.raises(ConfigError, match="time"):
        parse_time_bound(text)


def test_half_open_window_cuts_a_session_in_two() -> None:
    times = [DAY0 + 21600.0 + k for k in (-2, -1, 0, 1)]
    first = WindowCut(TimeWindow(end=parse_time_bound("06:00")))
    second = WindowCut(TimeWindow(start=parse_time_bound("06:00")))
    assert [first.keeps(t) for t in times] == [True, True, False, False]
    assert [second.keeps(t) for t in times] == [False, False, True, True]
    assert (first.before, first.after, second.before, second.after) == (0, 2, 2, 0)
    assert first.past_end(times[2]) and not first.past_end(times[1])


def test_time_of_day_end_before_start_crosses_midnight() -> None:
    window = TimeWindow(parse_time_bound("23:00"), parse_time_bound("01:00"))
    assert window.resolve(DAY0 + 3600.0 * 22) == (DAY0 + 23 * 3600.0, DAY0 + 25 * 3600.0)


def test_unbounded_window_keeps_everything() -> None:
    cut = WindowCut(TimeWindow())
    assert cut.keeps(None) and cut.keeps(1.0)
    assert TimeWindow().resolve(5.0) == (-math.inf, math.inf)
    bounded = WindowCut(TimeWindow(start=parse_time_bound("00:00")))
    assert not bounded.keeps(None) and bounded.undated == 1


def test_arguments() -> None:
    parser = argparse.ArgumentParser(exit_on_error=False)
    add_window_arguments(parser)
    window = window_of(parser.parse_args(["--start", "06:00", "--end", "2019-01-10T12:00Z"]))
    assert window.resolve(DAY0) == (DAY0 + 21600.0, DAY0 + 43200.0)
    assert window.describe() == "[06:00, 2019-01-10T12:00Z)"
    with pytest.raises(argparse.ArgumentError):
        parser.parse_args(["--start", "noon"])


def test_calibrate_and_replay_take_the_window(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """calibrate --end and replay --start cut one session into parts that share no epoch."""
    import json

    from markovgps.daemon.commands.cli import main
    from markovgps.drivers.nmea_out import gga_sentence, rmc_sentence

    t0 = DAY0 + 5 * 3600.0  # 05:00
    rng = np.random.default_rng(4)
    text = b""
    err = np.zeros(3)  # a correlated error (AR(1), 200 s) of about 1 m, plus white noise
    for k in range(3600):  # 05:00-06:00 at 1 Hz
        err = 0.995 * err + rng.normal(0.0, 0.1, 3)
        lat = 45.0 + (err[0] + rng.normal(0.0, 0.1)) * 1e-5
        lon = 7.0 + (err[1] + rng.normal(0.0, 0.1)) * 1e-5
        common = {"time_s": t0 + k, "lat_deg": lat, "lon_deg": lon}
        height = 300.0 + err[2] + rng.normal(0.0, 0.1)
        text += gga_sentence(**common, quality=1, alt_msl_m=height, geoid_sep_m=48.0)
        text += rmc_sentence(**common, valid=True, speed_mps=0.0, track_deg=0.0)
    path = tmp_path / "static.nmea"
    path.write_bytes(text)
    assert main(["calibrate", str(path), "--json", "--end", "05:40"]) == 0
    assert json.loads(capsys.readouterr().out)["epochs"] == 2400
    assert main(["replay", str(path), "--start", "05:40"]) == 0
    assert "epochs: 1200" in capsys.readouterr().out
