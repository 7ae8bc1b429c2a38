"""Acceptance: our decode of gpsd's regression logs against gpsd's expected output (.chk).

For every NMEA and TSIP log in the shared test data, gpsd's expected epochs are the last TPV
per ``time`` with a position and mode >= 2. Each must have an epoch of ours with the same
time and mode, lat/lon within 1e-6 degrees and, where both report it, the same height
(altHAE with altHAE, altMSL with altMSL) within 0.05 m. At least 98 % must match; every
remaining difference must be listed in ``KNOWN_DIFFERENCES`` with its reason (and every
entry there must still be a difference, so the table cannot go stale).

A second, packetizer-level test checks that the NMEA sentences our framer accepts are the
ones gpsd echoes in its .chk, apart from the documented cases.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

import pytest

from markovgps.drivers.decoder import StreamDecoder
from markovgps.drivers.epoch import Epoch
from markovgps.drivers.framing import Framer
from markovgps.drivers.gpsd_log import read_gpsd_log

LATLON_TOL_DEG = 1e-6
HEIGHT_TOL_M = 0.05
REQUIRED_FRACTION = 0.98

# (log name, gpsd's time) -> why our epoch differs. Each reason was checked by hand.
KNOWN_DIFFERENCES: dict[tuple[str, str], str] = {
    ("eXplorist210.log", "2006-05-20T20:06:20.303Z"): (
        "GLL is stamped .303 and GGA/RMC .300 in the same cycle; gpsd reports both times, "
        "we merge tags within 5 ms into one epoch stamped with the last position sentence"
    ),
    ("eXplorist210.log", "2006-05-20T20:06:21.297Z"): "as above (GLL .297 vs GGA .300)",
    ("eXplorist210.log", "2006-05-20T20:06:22.305Z"): "as above (GLL .305 vs GGA .310)",
    ("sl869.log", "2012-11-25T10:21:43.990Z"): (
        "the receiver says 2D (GSA mode 2, 3 satellites in GGA); gpsd keeps 3D because an "
        "earlier fix had an altitude (its no-downgrade rule); we report the receiver's 2D"
    ),
    ("sl869.log", "2012-11-25T10:21:44.000Z"): "as above",
    ("tcp-torture.log", "2027-08-08T19:32:21.000Z"): (
        "RMC says 2007-12-23; gpsd moved it 1024 weeks on in this run only (tcp-test.log, the "
        "same data without delay cookies, gives 2007-12-23 in its .chk); we keep the date sent"
    ),
}

# Logs whose accepted sentences differ from gpsd's echo, with the reason.
PACKETIZER_DIFFERENCES: dict[str, str] = {
    "gpsdf.log": "$IMGSA: gpsd's lexer has a talker whitelist without IM; we frame any talker",
    "rgm3800.log": "$LOG108: not a talker gpsd knows; we frame it (and decode nothing from it)",
    "isync.log": (
        "a GSV cut by a colliding sentence: gpsd stashes and resumes it, we drop the fragment"
    ),
}


@dataclass(frozen=True, slots=True)
class Comparison:
    log: str
    gpsd_time: str
    problem: str | None


def _logs(root: Path) -> list[Path]:
    logs = sorted(root.glob("nmea/*.log")) + sorted(root.glob("trimble/*.log"))
    assert logs, f"no logs under {root}"
    return logs


def _expected_epochs(chk: Path) -> dict[str, dict[str, object]]:
    """gpsd's last TPV per time, for TPVs with time, lat, lon and mode >= 2."""
    last: dict[str, dict[str, object]] = {}
    for line in chk.read_text(encoding="utf-8", errors="replace").splitlines():
        if not line.startswith('{"class":"TPV"'):
            continue
        tpv = json.loads(line)
        if "time" in tpv:
            last[str(tpv["time"])] = tpv
    return {
        time: tpv
        for time, tpv in last.items()
        if int(str(tpv.get("mode", 0))) >= 2 and "lat" in tpv and "lon" in tpv
    }


def _decode(log_path: Path) -> list[object]:
    log = read_gpsd_log(log_path)
    decoder = StreamDecoder(log_path.name, log.date_hint)
    return decoder.feed(log.body) + decoder.flush()


def _unix_s(iso: str) -> float:
    return datetime.fromisoformat(iso.replace("Z", "+00:00")).timestamp()


def _compare(name: str, tpv: dict[str, object], ours: Epoch | None) -> str | None:
    if ours is None:
        return "no epoch with this time"
    if int(ours.mode) != tpv["mode"]:
        return f"mode {int(ours.mode)} (gpsd {tpv['mode']})"
    lat, lon = float(str(tpv["lat"])), float(str(tpv["lon"]))
    if ours.lat_deg is None or ours.lon_deg is None:
        return "no position"
    if abs(ours.lat_deg - lat) > LATLON_TOL_DEG or abs(ours.lon_deg - lon) > LATLON_TOL_DEG:
        return f"position {ours.lat_deg},{ours.lon_deg} (gpsd {lat},{lon})"
    for value, member in ((ours.alt_hae_m, "altHAE"), (ours.alt_msl_m, "altMSL")):
        if value is not None and member in tpv:
            theirs = float(str(tpv[member]))
            if abs(value - theirs) > HEIGHT_TOL_M:
                return f"{member} {value} (gpsd {theirs})"
    return None


def _comparisons(root: Path) -> list[Comparison]:
    results = []
    for log_path in _logs(root):
        expected = _expected_epochs(log_path.with_name(log_path.name + ".chk"))
        ours: dict[int, Epoch] = {}
        for report in _decode(log_path):
            if isinstance(report, Epoch) and report.time_s is not None:
                ours[round(report.time_s * 1000)] = report
        for time, tpv in expected.items():
            epoch = ours.get(round(_unix_s(time) * 1000))
            results.append(Comparison(log_path.name, time, _compare(log_path.name, tpv, epoch)))
    return results


@pytest.fixture(scope="module")
def comparisons(gpsd_testdata: Path) -> list[Comparison]:
    return _comparisons(gpsd_testdata)


def test_every_log_replays_without_an_exception(gpsd_testdata: Path) -> None:
    for log_path in _logs(gpsd_testdata):
        reports = _decode(log_path)
        assert isinstance(reports, list), log_path.name


def test_our_epochs_match_gpsds_expected_output(comparisons: list[Comparison]) -> None:
    total = len(comparisons)
    matched = sum(1 for c in comparisons if c.problem is None)
    fraction = matched / total
    print(f"\nepochs matching gpsd: {matched}/{total} = {100 * fraction:.2f} %")
    unexplained = []
    for c in comparisons:
        if c.problem is None:
            continue
        reason = KNOWN_DIFFERENCES.get((c.log, c.gpsd_time))
        print(f"  {c.log} {c.gpsd_time}: {c.problem} -- {reason or 'UNEXPLAINED'}")
        if reason is None:
            unexplained.append(c)
    assert fraction >= REQUIRED_FRACTION
    assert not unexplained, f"{len(unexplained)} differences not in KNOWN_DIFFERENCES"
    still_different = {(c.log, c.gpsd_time) for c in comparisons if c.problem is not None}
    stale = set(KNOWN_DIFFERENCES) - still_different
    assert not stale, f"KNOWN_DIFFERENCES entries that now match: {sorted(stale)}"


def test_tsip_logs_are_part_of_the_acceptance(comparisons: list[Comparison]) -> None:
    tsip_logs = {c.log for c in comparisons if c.log.startswith("trimble-")}
    assert len(tsip_logs) == 6  # Lassen iQ x2, SMT 360 x2, SMTx, RES 720 (TSIP v1)


def _echoed_sentences(chk: Path) -> list[bytes]:
    lines = chk.read_bytes().split(b"\n")
    return [line.rstrip(b"\r") for line in lines if line[:1] in (b"$", b"!")]


def test_accepted_sentences_are_the_ones_gpsd_echoes(gpsd_testdata: Path) -> None:
    differing = set()
    for log_path in _logs(gpsd_testdata):
        if log_path.name.startswith("trimble-"):
            continue  # binary: gpsd's .chk holds its own pseudo-NMEA
        log = read_gpsd_log(log_path)
        framer = Framer()
        frames = framer.feed(log.body) + framer.flush()
        ours = [f.raw.rstrip(b"\r\n") for f in frames if f.protocol == "nmea"]
        # gpsd's harness filters out lines containing these words (regress-driver's sed)
        ours = [s for s in ours if not any(w in s for w in (b"WATCH", b"DEVICE", b"VERSION"))]
        if ours != _echoed_sentences(log_path.with_name(log_path.name + ".chk")):
            differing.add(log_path.name)
    assert differing == set(PACKETIZER_DIFFERENCES)
