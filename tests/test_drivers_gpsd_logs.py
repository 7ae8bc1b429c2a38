"""Acceptance: our decode of gpsd's regression logs against gpsd's expected output (.chk).

For every NMEA and TSIP log in the shared test data, gpsd's expected epochs are the last TPV
per ``time`` with a position and mode >= 2. Each must have an epoch of ours with the same
time and mode, lat/lon within 1e-6 degrees and, where both report it, the same height
(altHAE with altHAE, altMSL with altMSL) within 0.05 m; ``markovgps decode``'s TPV must have
gpsd's altHAE where the receiver gave altMSL and the geoid separation, and where it gives a
magnetic variation, gpsd's. Its epx/epy/epv are 1.96 times the sigmas of gpsd's GST of the
same time (gpsd itself prints DOP times a constant), and its satellites are the ones of
gpsd's SKY objects. At least 98 % must match; every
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

from markovgps.daemon.commands.decode import tpv_as_received
from markovgps.daemon.service import gpsd_json
from markovgps.drivers.decoder import StreamDecoder
from markovgps.drivers.epoch import Epoch
from markovgps.drivers.framing import Framer
from markovgps.drivers.gpsd_log import read_gpsd_log
from markovgps.drivers.sky import Sky

LATLON_TOL_DEG = 1e-6
HEIGHT_TOL_M = 0.05
MAGVAR_TOL_DEG = 0.05  # gpsd prints magvar with one decimal
EP_TOL_M = 0.0015  # our ep* from gpsd's GST (printed %.3f), times 1.96, printed %.3f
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


def _compare_members(tpv: dict[str, object], ours: Epoch) -> str | None:
    """altHAE (gpsd computes it from altMSL and the receiver's separation) and magvar (the
    receiver's, where it gave one; gpsd prints %.1f) of our decode TPV against gpsd's."""
    mine = {k: v for k, v in tpv_as_received(ours).items() if v is not None}  # as printed
    if "altHAE" in tpv and ours.geoid_sep_m is not None and ours.alt_msl_m is not None:
        if "altHAE" not in mine:
            return "no altHAE although the receiver gave altMSL and geoidSep"
        theirs = float(str(tpv["altHAE"]))
        if abs(float(str(mine["altHAE"])) - theirs) > HEIGHT_TOL_M:
            return f"altHAE {mine['altHAE']} (gpsd {theirs})"
    if "magvar" in mine:
        if "magvar" not in tpv:
            return f"magvar {mine['magvar']} (gpsd none)"
        if abs(float(str(mine["magvar"])) - float(str(tpv["magvar"]))) > MAGVAR_TOL_DEG:
            return f"magvar {mine['magvar']} (gpsd {tpv['magvar']})"
    return None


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
    return _compare_members(tpv, ours)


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


# Logs whose satellites (all PRNs of all SKY objects) differ from gpsd's, with the reason.
SKY_DIFFERENCES: dict[str, str] = {
    "garmin17n.log": "its only GSV set lacks part 1; gpsd reports the parts it got, we drop it",
    "quectel-eg25-g.log": "BeiDou comes in Quectel's $PQGSV, which gpsd reads and we do not",
    "quectel-eg25-g-2.log": "as above ($PQGSV)",
    "quectelLC79D-1.log": (
        "GSV sets whose parts change signal ID mid-set (4 parts, 1 satellite in part 3); "
        "gpsd keeps them, we drop the set"
    ),
    "trimble-lassen_iq-3dfix.log": "TSIP satellite packets (0x47, 0x5C, 0x6D) give no SKY yet",
    "trimble-lassen_iq.log": "as above",
    "trimble-ressmt360-dr.log": "as above (0x5D)",
    "trimble-smtx.log": "as above (0x5D)",
}


def _chk_objects(log_path: Path, cls: str) -> list[dict[str, object]]:
    chk = log_path.with_name(log_path.name + ".chk")
    prefix = '{"class":"' + cls + '"'
    lines = chk.read_text(encoding="utf-8", errors="replace").splitlines()
    return [json.loads(line) for line in lines if line.startswith(prefix)]


def test_satellites_are_gpsds(gpsd_testdata: Path) -> None:
    differing = {}
    for log_path in _logs(gpsd_testdata):
        theirs = {
            int(str(sat["PRN"]))
            for sky in _chk_objects(log_path, "SKY")
            for sat in sky.get("satellites", [])  # type: ignore[attr-defined]
        }
        ours = set()
        for report in _decode(log_path):
            sky = gpsd_json.sky_object(report) if isinstance(report, Sky) else None
            ours |= {int(str(s["PRN"])) for s in (sky or {}).get("satellites", [])}  # type: ignore[attr-defined]
        if ours != theirs:
            differing[log_path.name] = (sorted(theirs - ours)[:5], sorted(ours - theirs)[:5])
    assert set(differing) == set(SKY_DIFFERENCES), differing


def test_error_estimates_are_the_receivers_gst_at_95_percent(gpsd_testdata: Path) -> None:
    compared = 0
    for log_path in _logs(gpsd_testdata):
        gsts = {str(g["time"]): g for g in _chk_objects(log_path, "GST") if "time" in g}
        if not gsts:
            continue
        for report in _decode(log_path):
            if not isinstance(report, Epoch) or report.time_s is None or not report.has_position:
                continue
            gst = gsts.get(gpsd_json.iso8601_ms(report.time_s))
            if gst is None or "lat" not in gst or "lon" not in gst:
                continue
            tpv = tpv_as_received(report)
            pairs = [("epx", "lon"), ("epy", "lat")]
            if report.mode == 3 and "alt" in gst:
                pairs.append(("epv", "alt"))
            for member, sigma in pairs:
                expected = gpsd_json.Z95_1D * float(str(gst[sigma]))
                assert abs(float(str(tpv[member])) - expected) <= EP_TOL_M, (log_path, tpv)
            # the 95 % circle of a covariance with largest eigenvalue l lies between
            # 1.96 sqrt(l) and 2.4477 sqrt(l) (the 2-D chi radius), and l lies between the
            # larger diagonal element and the trace
            var_lat, var_lon = float(str(gst["lat"])) ** 2, float(str(gst["lon"])) ** 2
            eph = float(str(tpv["eph"]))
            low = gpsd_json.Z95_1D * max(var_lat, var_lon) ** 0.5 - EP_TOL_M
            assert low <= eph <= 2.4477 * (var_lat + var_lon) ** 0.5 + EP_TOL_M
            compared += 1
    assert compared > 100  # 149 GST epochs in the development set
