"""The GPS week of RT17 measurements: the stream's ephemerides, then a date hint, then the
configured ``[device] gps_week``, through the daemon's FixStream and ``decode --gps-week``.

The recording is ``rt17e_20140706.rt17`` (GPS week 1800): two measurement epochs come
before its first ephemeris.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from rt17_data import rt17_file

from markovgps.core.errors import PositioningError
from markovgps.core.gnss.types import GpsEphemeris, ObservationEpoch
from markovgps.daemon.commands.cli import main
from markovgps.daemon.config import ConfigInvalidError, load_config
from markovgps.daemon.tracking.fix import SmoothedFix
from markovgps.daemon.tracking.session import open_session
from markovgps.daemon.tracking.stream import FixStream
from markovgps.drivers.trimble_records import RawMeasurementEpoch

RECORDING = "rt17e_20140706.rt17"
WEEK = 1800


def _run(gps_week: int | None) -> tuple[list[RawMeasurementEpoch], list[SmoothedFix]]:
    """The measurement records before the first ephemeris, and every fix, of the stream."""
    stream = FixStream(open_session(str(rt17_file(RECORDING))), gps_week=gps_week)
    stream.open()
    outputs = list(stream.run())
    first_eph = next(i for i, o in enumerate(outputs) if isinstance(o, GpsEphemeris))
    early = [o for o in outputs[:first_eph] if isinstance(o, RawMeasurementEpoch)]
    assert early, "the recording starts with measurements before its first ephemeris"
    later = [o for o in outputs[first_eph:] if isinstance(o, RawMeasurementEpoch)]
    assert later and all(r.gps_week == WEEK for r in later)  # the ephemerides' week
    return early, [o for o in outputs if isinstance(o, SmoothedFix)]


def test_the_configured_week_dates_records_until_an_ephemeris_gives_it(tmp_path: Path) -> None:
    path = tmp_path / "markovgps.toml"
    path.write_text(f"[device]\ngps_week = {WEEK - 100}\n", encoding="utf-8")
    configured = load_config(path).device.gps_week
    assert configured == WEEK - 100
    early_none, fixes_none = _run(None)
    early_cfg, fixes_cfg = _run(configured)
    # no week source before the first ephemeris (the replay's clock starts at 0)
    assert all(r.gps_week is None and r.time_s is None for r in early_none)
    assert all(r.gps_week == configured and r.time_s is not None for r in early_cfg)
    # a wrong configured week does not move a computed fix: the ephemerides come first
    assert fixes_cfg and [f.raw.time_s for f in fixes_cfg] == [f.raw.time_s for f in fixes_none]


@pytest.mark.parametrize("text", ["-1", "10000", '"1800"', "1800.5"])
def test_an_invalid_configured_week_is_refused(tmp_path: Path, text: str) -> None:
    path = tmp_path / "markovgps.toml"
    path.write_text(f"[device]\ngps_week = {text}\n", encoding="utf-8")
    with pytest.raises(ConfigInvalidError, match="gps_week"):
        load_config(path)


def test_a_position_without_a_week_names_the_three_sources() -> None:
    stream = FixStream(open_session(str(rt17_file(RECORDING))))
    with pytest.raises(PositioningError) as caught:
        stream.decoder.positioner.position(ObservationEpoch(None, 345_600.0, ()))
    text = str(caught.value)
    assert "no ephemeris" in text  # the stream's own ephemerides
    assert "--date" in text and "# Date:" in text  # a date hint
    assert "[device] gps_week" in text and "--gps-week" in text  # the configuration


def test_decode_takes_a_gps_week(capsys: pytest.CaptureFixture[str]) -> None:
    path = str(rt17_file(RECORDING))
    assert main(["decode", path, "--spp", "--gps-week", str(WEEK), "--counters"]) == 0
    assert main(["decode", path, "--spp", "--gps-week", "-3"]) == 2
    assert "--gps-week -3" in capsys.readouterr().err
