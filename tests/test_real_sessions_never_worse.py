"""The product rule on real recordings: with no configuration, the served and the smoothed
fix are never worse than the receiver's own (issue 9's definition, core/evaluation.py's
``never_worse``: per-axis RMS and horizontal p95 within 1.05 x raw, worst epoch within
raw + 0.5 m), scored against each recording's independent truth.

The short recordings run here (seconds each); the 12-hour MTK3339 mast and the figures
beside running means and targets are bench/real_sessions.py's."""

from __future__ import annotations

from pathlib import Path

import pytest

from markovgps.daemon.commands.evaluate.session import evaluate_session
from markovgps.daemon.config import load_daemon_config

CASES = {
    # (session, truth) relative to the real test data folder; "mean" = the session's own mean
    "nagoya-urban-drive": ("nagoya-urban-drive/rover_1Hz_spp.pos",
                           "nagoya-urban-drive/reference_1Hz.pos"),
    "f9k-span-drive": ("f9k-span-drive/MTV.Local1.ublox-F9K.20200206-181434.nmea.gz",
                       "f9k-span-drive/MTV.Local1.SPAN.20200206-181434.gga"),
    # its velocity is the backward difference of its own fixes (core/velocity_source.py)
    "copernicus": ("trimble-tsip/copernicus2.tsip", "mean"),
    "thunderbolt": ("trimble-tsip/thunderbolt.tsip", "fix:-37.7852,145.1254,157.5"),
}  # fmt: skip


@pytest.mark.parametrize("name", sorted(CASES))
def test_defaults_never_serve_worse_than_the_receiver(real_testdata: Path, name: str) -> None:
    session, truth = CASES[name]
    if truth != "mean" and not truth.startswith("fix:"):
        truth = str(real_testdata / truth)
    result = evaluate_session(str(real_testdata / session), truth, load_daemon_config(None))
    ev = result.evaluation
    assert ev.scores["raw"].matched > 50
    assert result.smoothing_error is None
    for series in ("filtered", "smoothed"):
        verdict = ev.verdicts[series]
        assert verdict.ok, f"{name} {series}: {[str(c) for c in verdict.failed]}"


def test_the_copernicus_velocity_is_set_aside(real_testdata: Path) -> None:
    """Its velocity explains the fix's own 1 s steps (correlation 0.9): taken as Doppler it
    walked the estimate 1.4 m east of the fixes' mean (raw 1.08 m)."""
    result = evaluate_session(
        str(real_testdata / "trimble-tsip/copernicus2.tsip"), "mean", load_daemon_config(None)
    )
    epochs = result.counters.epochs
    assert result.counters.velocity_set_aside > epochs / 2
