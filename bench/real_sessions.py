"""Issue 9's table: real recordings and realistic simulations, raw against filtered and smoothed.

For every recording of ``../shared/testdata/real/`` that carries positions, and for the
simulated scenarios, the session goes through ``markovgps evaluate``'s pipeline (the daemon's
filter with the configuration named, the RTS smoother, scored against the truth:
:func:`markovgps.daemon.commands.evaluate.session.evaluate_session`) and the benchmark prints

* a table per case: raw, filtered, smoothed and the baseline (the running mean of the raw
  fixes) side by side: RMS east/north/up/horizontal, horizontal p95 and worst (m), NEES and
  95 % coverage per axis, horizontal RMS against raw;
* ``name: value`` lines: ``<case>_<series>_rms_h_m``, ``<case>_<series>_vs_raw_rms_h``, and
  per target of the issue ``<case>_target_<check>: value (limit) ok|FAILED``.

Cases:

* ``nagoya_{default,vehicle}``: the mosaic-X5 single-point ``.pos`` against the Applanix
  reference ``.pos``;
* ``f9k_{default,vehicle}``: the ZED-F9K NMEA against NovAtel SPAN's GGA;
* ``mtk_{static,quasi_static}``: calibrated with ``calibrate --end 06:00 --motion M
  --write-config``, evaluated with ``--start 06:00`` against the mean of the whole 12 h file;
  ``mtk_default`` the same window with no configuration at all;
* ``thunderbolt``: the Thunderbolt's TSIP fixes against its surveyed point (the README's,
  rounded to 1e-4 degree: about 5 m); ``copernicus``: the Copernicus II's 0x8F-23 fixes
  against their own mean (a static antenna without a surveyed point);
* ``geonet_*``: single-point fixes of the two GEONET RINEX sessions against their headers'
  APPROX POSITION; ``nagoya_static_rinex``: the mosaic-X5 RINEX against rover_position.txt;
* ``sim_{drive,walk}_{default,vehicle}``, ``sim_static_default``: ``sim:?motion=M&seed=S``
  for 1 h, seeds 1-3 (``--sim-seeds``), pooled (the RMS over all epochs of all seeds; p95
  and worst of the pooled errors); the simulated receiver's error is one GM2 of 3.6
  minutes (``SIM_ERROR``), not the default's two scales;
* ``city_{default,vehicle}``: issue 9's realistic simulated drive, 20 seeds of 2 h
  (``--seeds`` fewer for a quick look), and ``stop_and_go_default`` (harder manoeuvres).

The RT17 files are not listed (the 2014-07-05 set has a wrong receiver clock, the 07-06
one is 22 minutes at 15 s). Progress goes to stderr when it is a terminal.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from markovgps.core.evaluation import Check, Score, never_worse, score
from markovgps.daemon.commands.cli import main as cli_main
from markovgps.daemon.commands.evaluate.report import Evaluation
from markovgps.daemon.commands.evaluate.session import SessionEvaluation, evaluate_session
from markovgps.daemon.config import load_daemon_config
from markovgps.daemon.tracking.window import TimeWindow, parse_time_bound

REPO = Path(__file__).resolve().parents[1]
SERIES = ("raw", "filtered", "smoothed", "baseline")


def real_root() -> Path:
    import os

    override = os.environ.get("MARKOVGPS_TESTDATA")
    if override:
        base = Path(override)
        return base / "real" if (base / "real").is_dir() else base.parent / "real"
    for candidate in (
        REPO.parent / "shared" / "testdata" / "real",
        Path("/work/shared/testdata/real"),
    ):
        if candidate.is_dir():
            return candidate
    return REPO.parent / "shared" / "testdata" / "real"


@dataclass
class Case:
    """One row group of the table: a session, its truth, a configuration, a window."""

    name: str
    sessions: list[str]  # several: simulated seeds, pooled
    truth: str | None
    config: Path | None = None
    window: TimeWindow | None = None
    max_epochs: int | None = None
    targets: Callable[[Evaluation], list[Check]] | None = None
    results: list[SessionEvaluation] = field(default_factory=list)


# -- pooling over seeds ---------------------------------------------------------------------


def pooled(results: list[SessionEvaluation]) -> Evaluation:
    """One Evaluation over the concatenated matched epochs of several sessions."""
    if len(results) == 1:
        return results[0].evaluation
    evs = [r.evaluation for r in results]
    names = [n for n in SERIES if all(n in e.series.fixes for e in evs)]
    t = np.concatenate([e.series.time_s + 1e6 * k for k, e in enumerate(evs)])
    truth = np.concatenate([e.series.truth for e in evs])
    scores: dict[str, Score] = {}
    for name in names:
        fix = np.concatenate([e.series.fixes[name] for e in evs])
        sig = [e.series.sigmas[name] for e in evs]
        sigma = None if any(s is None for s in sig) else np.concatenate(sig)  # type: ignore[arg-type]
        scores[name] = score(t, truth, fix, sigma, unmatched=sum(e.series.unmatched for e in evs))
    verdicts = {
        n: never_worse(scores[n], scores["raw"]) for n in ("filtered", "smoothed") if n in scores
    }
    return Evaluation(evs[0].truth, sum(e.epochs for e in evs), scores, verdicts, evs[0].series)


# -- the targets ----------------------------------------------------------------------


def never_worse_checks(
    ev: Evaluation, names: tuple[str, ...] = ("filtered", "smoothed")
) -> list[Check]:
    """One check per series: the number of never-worse criteria that fail (limit 0)."""
    out: list[Check] = []
    for name in names:
        if name in ev.verdicts:
            out.append(Check(f"{name}_never_worse", len(ev.verdicts[name].failed), 0.0))
    return out


def nagoya_vehicle_targets(ev: Evaluation) -> list[Check]:
    raw, f = ev.scores["raw"], ev.scores["filtered"]
    checks = [
        Check("filtered_rms_h_vs_raw", f.rms_h_m / raw.rms_h_m, 0.8),
        Check("filtered_h_p95", f.h_p95_m, raw.h_p95_m),
    ]
    if "smoothed" in ev.scores:
        checks.append(
            Check("smoothed_rms_h_vs_raw", ev.scores["smoothed"].rms_h_m / raw.rms_h_m, 0.75)
        )
    return checks + never_worse_checks(ev)


def _coverage_checks(name: str, s: Score) -> list[Check]:
    if s.coverage_enu is None:
        return [Check(f"{name}_coverage95", math.nan, 0.995, 0.90)]
    return [
        Check(f"{name}_coverage95_{axis}", v, 0.995, 0.90)
        for axis, v in zip(("east", "north", "up"), s.coverage_enu[1], strict=True)
    ]


def mtk_static_targets(ev: Evaluation) -> list[Check]:
    raw, f, base = ev.scores["raw"], ev.scores["filtered"], ev.scores["baseline"]
    checks = [
        Check(
            f"filtered_rms_{axis}", f.rms_enu_m[i], min(raw.rms_enu_m[i], 1.1 * base.rms_enu_m[i])
        )
        for i, axis in enumerate(("east", "north", "up"))
    ]
    return checks + _coverage_checks("filtered", f) + never_worse_checks(ev)


def mtk_quasi_static_targets(ev: Evaluation) -> list[Check]:
    raw, f = ev.scores["raw"], ev.scores["filtered"]
    ratio = Check("filtered_rms_h_vs_raw", f.rms_h_m / raw.rms_h_m, 0.9)
    return [ratio, *_coverage_checks("filtered", f), *never_worse_checks(ev)]


def city_targets(ev: Evaluation) -> list[Check]:
    raw, f = ev.scores["raw"], ev.scores["filtered"]
    checks = [
        Check("filtered_rms_h_vs_raw", f.rms_h_m / raw.rms_h_m, 0.8),
        Check("filtered_h_worst", f.h_worst_m, raw.h_worst_m),
    ]
    if "smoothed" in ev.scores:
        checks.append(Check("smoothed_rms_h_vs_filtered", ev.scores["smoothed"].rms_h_m, f.rms_h_m))
    if f.coverage_enu is not None:
        checks += [
            Check(f"filtered_coverage95_{axis}", v, 1.0, 0.85)
            for axis, v in zip(("east", "north", "up"), f.coverage_enu[1], strict=True)
        ]
    return checks


def sim_targets(ev: Evaluation) -> list[Check]:
    return never_worse_checks(ev)


# -- output ---------------------------------------------------------------------------------


def _f(v: float | None, d: int = 2) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{v:.{d}f}"


def print_case(case: Case, ev: Evaluation, seconds: float) -> None:
    raw = ev.scores["raw"]
    print(
        f"## {case.name}: {ev.truth}; {ev.epochs} epochs, {raw.matched} matched, "
        f"{raw.unmatched} unmatched"
    )
    print(
        "| series | rms e | rms n | rms u | rms h | h p95 | h worst | NEES e/n/u "
        "| in 95 % e/n/u | h vs raw |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name in SERIES:
        s = ev.scores.get(name)
        if s is None:
            continue
        nees = "-" if s.nees_enu is None else "/".join(_f(v, 2) for v in s.nees_enu)
        cov = "-" if s.coverage_enu is None else "/".join(_f(v, 3) for v in s.coverage_enu[1])
        ratio = s.rms_h_m / raw.rms_h_m if raw.rms_h_m else math.nan
        print(
            f"| {name} | {_f(s.rms_enu_m[0])} | {_f(s.rms_enu_m[1])} | {_f(s.rms_enu_m[2])} | "
            f"{_f(s.rms_h_m)} | {_f(s.h_p95_m)} | {_f(s.h_worst_m)} | {nees} | {cov} "
            f"| {_f(ratio, 3)} |"
        )
    for name in SERIES:
        s = ev.scores.get(name)
        if s is not None:
            print(f"{case.name}_{name}_rms_h_m: {s.rms_h_m:.4f}")
            if name != "raw":
                print(f"{case.name}_{name}_vs_raw_rms_h: {s.rms_h_m / raw.rms_h_m:.4f}")
    gated = sum(r.counters.gated for r in case.results)
    filtered = sum(r.counters.filtered for r in case.results)
    print(f"{case.name}_gated_epochs: {gated} of {filtered}")
    unconfirmed = sum(r.counters.unconfirmed for r in case.results)
    held = sum(r.counters.time_rejects for r in case.results)
    print(f"{case.name}_withheld_epochs: {unconfirmed} unconfirmed, {held} for their time tag")
    errors = {r.smoothing_error for r in case.results if r.smoothing_error}
    if errors:
        print(f"{case.name}_smoothing_error: {'; '.join(sorted(errors))}")
    for name, verdict in ev.verdicts.items():
        failed = ", ".join(f"{c.name} {_f(c.value)} > {_f(c.limit)}" for c in verdict.failed)
        print(
            f"{case.name}_{name}_never_worse: {'ok' if verdict.ok else 'FAILED (' + failed + ')'}"
        )
    if case.targets is not None:
        for c in case.targets(ev):
            if c.name.endswith("_never_worse"):
                continue
            low = "" if c.low is None else f"{_f(c.low, 3)}-"
            print(
                f"{case.name}_target_{c.name}: {_f(c.value, 3)} (limit {low}{_f(c.limit, 3)}) "
                f"{'ok' if c.ok else 'FAILED'}"
            )
    print(f"{case.name}_seconds: {seconds:.1f}")
    print()


def summary_row(name: str, ev: Evaluation, checks: list[Check]) -> str:
    raw = ev.scores["raw"].rms_h_m
    cells = [_f(ev.scores[n].rms_h_m) if n in ev.scores else "-" for n in SERIES]
    ratios = [
        _f(ev.scores[n].rms_h_m / raw, 3) if n in ev.scores else "-"
        for n in ("filtered", "smoothed")
    ]
    met = sum(c.ok for c in checks)
    failed = [c.name for c in checks if not c.ok]
    verdict = f"{met}/{len(checks)}" + (f" (failed: {', '.join(failed)})" if failed else "")
    return f"| {name} | {' | '.join(cells)} | {' | '.join(ratios)} | {verdict} |"


def progress(text: str) -> None:
    if sys.stderr.isatty():
        sys.stderr.write(f"\r\x1b[K{text}")
        sys.stderr.flush()


# -- the cases --------------------------------------------------------------------------------


def write_config(directory: Path, name: str, text: str) -> Path:
    path = directory / f"{name}.toml"
    path.write_text(text)
    return path


def calibrated_config(directory: Path, session: Path, motion: str) -> Path:
    """``calibrate SESSION --end 06:00 --motion M --write-config``, as a user would run it."""
    out = directory / f"mtk_{motion}.toml"
    argv = [
        "calibrate",
        str(session),
        "--end",
        "06:00",
        "--motion",
        motion,
        "--write-config",
        str(out),
    ]
    import contextlib
    import io

    with contextlib.redirect_stdout(io.StringIO()):
        status = cli_main(argv)
    if status != 0:
        raise RuntimeError(f"calibrate failed ({status}): {' '.join(argv)}")
    return out


def cases(root: Path, tmp: Path, seeds: int, sim_seeds: int, only: set[str] | None) -> list[Case]:
    vehicle = write_config(tmp, "vehicle", '[motion]\nmodel = "vehicle"\n')
    nagoya = root / "nagoya-urban-drive"
    f9k = root / "f9k-span-drive"
    mtk = root / "mtk3339-static" / "190110-first-12h.nmea.gz"
    thunderbolt = root / "trimble-tsip" / "thunderbolt.tsip"
    after_six = TimeWindow(start=parse_time_bound("06:00"))
    out: list[Case] = []

    def want(name: str) -> bool:
        return only is None or any(name.startswith(o) for o in only)

    if nagoya.is_dir():
        for label, cfg in (("default", None), ("vehicle", vehicle)):
            out.append(
                Case(
                    f"nagoya_{label}",
                    [str(nagoya / "rover_1Hz_spp.pos")],
                    str(nagoya / "reference_1Hz.pos"),
                    cfg,
                    targets=nagoya_vehicle_targets if label == "vehicle" else never_worse_checks,
                )
            )
    if f9k.is_dir():
        for label, cfg in (("default", None), ("vehicle", vehicle)):
            out.append(
                Case(
                    f"f9k_{label}",
                    [str(f9k / "MTV.Local1.ublox-F9K.20200206-181434.nmea.gz")],
                    str(f9k / "MTV.Local1.SPAN.20200206-181434.gga"),
                    cfg,
                    targets=never_worse_checks,
                )
            )
    if mtk.is_file():
        truth = f"mean:{mtk}"
        if want("mtk_static"):
            out.append(
                Case(
                    "mtk_static",
                    [str(mtk)],
                    truth,
                    calibrated_config(tmp, mtk, "static"),
                    after_six,
                    targets=mtk_static_targets,
                )
            )
        if want("mtk_quasi_static"):
            out.append(
                Case(
                    "mtk_quasi_static",
                    [str(mtk)],
                    truth,
                    calibrated_config(tmp, mtk, "quasi-static"),
                    after_six,
                    targets=mtk_quasi_static_targets,
                )
            )
        out.append(
            Case("mtk_default", [str(mtk)], truth, None, after_six, targets=never_worse_checks)
        )
    for obs in sorted((root / "geonet-rinex").glob("*.05o")):
        # the station's coordinate: the header's APPROX POSITION XYZ (the network's)
        approx = next(ln for ln in obs.read_text().splitlines() if "APPROX POSITION XYZ" in ln)
        x, y, z = approx.split()[:3]
        out.append(
            Case(
                f"geonet_{obs.stem[:4]}",
                [str(obs)],
                f"ecef:{x},{y},{z}",
                None,
                targets=never_worse_checks,
            )
        )
    static_rinex = root / "nagoya-static-rinex"
    if (static_rinex / "rover.obs.gz").is_file():
        lat, lon, hae = (static_rinex / "rover_position.txt").read_text().split()[:3]
        out.append(
            Case(
                "nagoya_static_rinex",
                [f"replay:{static_rinex / 'rover.obs.gz'}?nav={static_rinex / 'base.nav'}"],
                f"fix:{lat},{lon},{hae}",
                None,
                targets=never_worse_checks,
            )
        )
    copernicus = root / "trimble-tsip" / "copernicus2.tsip"
    if copernicus.is_file():
        out.append(Case("copernicus", [str(copernicus)], "mean", None, targets=never_worse_checks))
    if thunderbolt.is_file():
        out.append(
            Case(
                "thunderbolt",
                [str(thunderbolt)],
                "fix:-37.7852,145.1254,157.5",
                None,
                targets=never_worse_checks,
            )
        )
    for motion in ("static", "drive", "walk"):
        for label, cfg in (("default", None), ("vehicle", vehicle)):
            if motion == "static" and cfg is not None:
                continue  # a mast is not a vehicle
            out.append(
                Case(
                    f"sim_{motion}_{label}",
                    [f"sim:?motion={motion}&seed={s}" for s in range(1, sim_seeds + 1)],
                    None,
                    cfg,
                    max_epochs=3600,
                    targets=sim_targets,
                )
            )
    for label, cfg in (("default", None), ("vehicle", vehicle)):
        out.append(
            Case(
                f"city_{label}",
                [f"sim:?motion=city&seed={s}" for s in range(1, seeds + 1)],
                None,
                cfg,
                max_epochs=7200,
                targets=city_targets,
            )
        )
    out.append(
        Case(
            "stop_and_go_default",
            [f"sim:?motion=stop-and-go&seed={s}" for s in range(1, min(seeds, 5) + 1)],
            None,
            None,
            max_epochs=7200,
            targets=city_targets,
        )
    )
    return [c for c in out if want(c.name)]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20, help="seeds of the realistic drives (20)")
    parser.add_argument("--sim-seeds", type=int, default=3, help="seeds of sim drive/walk (3)")
    parser.add_argument("--only", nargs="*", default=None, help="case name prefixes to run")
    args = parser.parse_args()
    import logging

    logging.basicConfig(level=logging.ERROR)
    root = real_root()
    print(f"testdata: {root}")
    failed = 0
    summary: list[str] = []
    with tempfile.TemporaryDirectory() as tmp:
        for case in cases(
            root, Path(tmp), args.seeds, args.sim_seeds, set(args.only) if args.only else None
        ):
            cfg = load_daemon_config(case.config)
            t0 = time.monotonic()
            for k, session in enumerate(case.sessions, 1):
                progress(f"{case.name}: {session} ({k}/{len(case.sessions)})")
                case.results.append(
                    evaluate_session(
                        session, case.truth, cfg, window=case.window, max_epochs=case.max_epochs
                    )
                )
            progress("")
            ev = pooled(case.results)
            print_case(case, ev, time.monotonic() - t0)
            checks = [] if case.targets is None else case.targets(ev)
            # issue 9: the smoother works with every model (no singular matrix)
            unsmoothed = sum(r.smoothing_error is not None for r in case.results)
            checks.append(Check("smoothed_available_failures", unsmoothed, 0.0))
            failed += sum(not c.ok for c in checks)
            summary.append(summary_row(case.name, ev, checks))
    print("## summary: horizontal RMS (m), against raw; targets met")
    print("| case | raw | filtered | smoothed | baseline | filtered/raw | smoothed/raw | targets |")
    print("|---|---|---|---|---|---|---|---|")
    for line in summary:
        print(line)
    print(f"targets_failed: {failed}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
