"""``markovgps calibrate SESSION``: the paper's error analysis of a static session.

Reads the fixes of a stationary receiver, takes their mean (or median) as the reference, and
per axis (east/north/up, or ECEF x/y/z with ``--frame ecef``) fits the second-order
Gauss-Markov error model and scans AR(1..20). Prints a table, or one JSON object with
``--json``; ``--plots DIR`` writes the paper's figures as PNG files. The computation is
:mod:`markovgps.core.calibration`; this module reads, prints and draws.
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

from markovgps.core.errors import MarkovGpsError, ProtocolError
from markovgps.daemon.tracking.window import WindowCut, add_window_arguments, window_of
from markovgps.drivers.epoch import Epoch

if TYPE_CHECKING:  # the computation (scipy) is imported by run(), not by `markovgps --help`
    from markovgps.core.calibration import AxisCalibration, SessionCalibration

log = logging.getLogger(__name__)

Fix = tuple[float, float, float, float]  # time_s, lat_deg, lon_deg, alt_m
CSV_COLUMNS = ("time_s", "lat_deg", "lon_deg", "alt_m")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``markovgps calibrate``."""
    parser.add_argument(
        "session",
        help="the static session: a CSV file (time_s,lat_deg,lon_deg,alt_m) or a receiver "
        "log/recording",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument(
        "--frame",
        choices=["enu", "ecef"],
        default="enu",
        help="axes: local east/north/up at the reference (default) or ECEF x/y/z (the paper's)",
    )
    parser.add_argument(
        "--reference",
        choices=["mean", "median"],
        default="mean",
        help="reference position: mean of all fixes (default) or median (drops gross outliers)",
    )
    parser.add_argument(
        "--max-order", type=int, default=20, help="highest AR order scanned (default: 20)"
    )
    parser.add_argument(
        "--pole-order", type=int, default=10, help="AR order whose poles are shown (default: 10)"
    )
    parser.add_argument(
        "--ar-period-s",
        type=float,
        default=None,
        help="sampling period of the AR scan, a multiple of the fix period (default: automatic, "
        "coarse enough that white noise does not mask the AR structure; give the fix period "
        "for the paper's literal analysis)",
    )
    parser.add_argument(
        "--dt-s",
        type=float,
        default=None,
        help="nominal fix period in seconds (default: the median spacing of the time tags)",
    )
    parser.add_argument(
        "--ci-level", type=float, default=0.95, help="confidence level (default: 0.95)"
    )
    parser.add_argument("--plots", type=Path, metavar="DIR", help="write the figures as PNGs")
    parser.add_argument(
        "--write-config",
        type=Path,
        metavar="FILE",
        help="write a complete daemon configuration with the fitted error model (east/north/up)",
    )
    parser.add_argument(
        "--motion",
        choices=["static", "quasi-static", "vehicle"],
        default="quasi-static",
        help="the motion model written with --write-config (default: quasi-static, the paper's)",
    )
    parser.add_argument(
        "--duration-s",
        type=float,
        default=None,
        help="for a device URI: stop reading after this long (default: until the source ends "
        "or Ctrl-C)",
    )
    add_window_arguments(parser)


def _read_csv(path: Path) -> list[Fix]:
    """Fixes of a CSV file; a header line and '#' comments are allowed, bad rows skipped."""
    fixes: list[Fix] = []
    bad = 0
    with path.open(newline="", encoding="utf-8", errors="replace") as handle:
        for row in csv.reader(handle):
            if not row or row[0].lstrip().startswith("#") or row[0].strip() == CSV_COLUMNS[0]:
                continue
            try:
                values = tuple(float(cell) for cell in row[:4])
            except ValueError:
                bad += 1
                continue
            if len(values) != 4 or not all(math.isfinite(v) for v in values):
                bad += 1
                continue
            fixes.append((values[0], values[1], values[2], values[3]))
    if bad:
        log.warning("%s: skipped %d malformed rows", path, bad)
    return fixes


def _fix_of(epoch: Epoch) -> Fix | None:
    """(time_s, lat, lon, height) of an epoch with a position, a time and a height."""
    height = epoch.height_m
    if not epoch.has_position or epoch.time_s is None or height is None:
        return None
    assert epoch.lat_deg is not None and epoch.lon_deg is not None
    return (epoch.time_s, epoch.lat_deg, epoch.lon_deg, height)


def _read_session(session: str, duration_s: float | None) -> list[Fix]:
    """Fixes of a recorded file or a device URI through the tracking layer (no filter),
    until the source ends, ``duration_s`` passes, or Ctrl-C."""
    from markovgps.daemon.tracking.fix import SmoothedFix
    from markovgps.daemon.tracking.session import open_session
    from markovgps.daemon.tracking.stream import FixStream

    stream = FixStream(open_session(session))
    stream.open()
    fixes: list[Fix] = []
    unusable = 0
    for output in stream.run(duration_s=duration_s):
        if isinstance(output, SmoothedFix):
            fix = _fix_of(output.raw)
            if fix is not None:
                fixes.append(fix)
            else:
                unusable += output.raw.has_position
    if stream.interrupted:
        log.info("%s: stopped by Ctrl-C; calibrating what was read", session)
    if unusable:
        log.warning("%s: skipped %d fixes without a date/time or an altitude", session, unusable)
    return fixes


def load_fixes(session: str, duration_s: float | None = None) -> Sequence[Fix]:
    """The fixes (time_s, lat_deg, lon_deg, alt_m) of a session file or device URI.

    A ``.csv`` file is read as CSV; other files and device URIs go through the tracking
    layer (:class:`markovgps.daemon.tracking.stream.FixStream`, no filter) until the source
    ends, ``duration_s`` passes, or Ctrl-C.
    """
    path = Path(session)
    if not path.is_file() and ":" not in session:
        raise ProtocolError(f"{session}: not a file (and not a device URI)")
    if path.is_file() and path.suffix.lower() == ".csv":
        return _read_csv(path)
    return _read_session(session, duration_s)


def _pair(values: tuple[float, float]) -> list[float]:
    return [values[0], values[1]]


def _axis_json(axis: AxisCalibration) -> dict[str, object]:
    from markovgps.core.gauss_markov_fit import X_1E  # scipy: imported lazily

    gm = axis.gm
    return {
        "beta_per_s": gm.beta_per_s,
        "sigma_u_m": gm.sigma_u_m,
        "tau_star_s": gm.tau_star_s,
        "tau_star_model_s": X_1E / gm.beta_per_s,
        "beta_1e_per_s": gm.beta_1e_per_s,
        "sigma_w": gm.sigma_w,
        "white_sigma_m": gm.white_sigma_m,
        "beta_ci_per_s": _pair(gm.beta_ci_per_s),
        "sigma_u_ci_m": _pair(gm.sigma_u_ci_m),
        "ci_level": gm.ci_level,
        "ar_period_s": axis.ar_period_s,
        "ar": [
            {"order": f.order, "fpe": f.fpe_m2, "aic": f.aic, "residual_var_m2": f.residual_var_m2}
            for f in axis.ar.fits
        ],
        "fpe_knee_order": axis.fpe_knee_order,
        "aic_min_order": axis.aic_min_order,
        f"ar{axis.pole_order}_poles": [[p.real, p.imag] for p in axis.poles],
        f"ar{axis.pole_order}_dominant": [[p.real, p.imag] for p in axis.dominant],
        "warnings": list(axis.warnings),
    }


def to_json(result: SessionCalibration) -> dict[str, object]:
    """The ``--json`` object."""
    errors = result.errors
    grid = errors.grid
    lat, lon, alt = errors.reference
    return {
        "epochs": result.epochs,
        "duration_s": result.duration_s,
        "dt_s": grid.dt_s,
        "missing_slots": grid.missing,
        "merged_fixes": grid.merged,
        "off_grid_fixes": grid.off_grid,
        "outliers": errors.outliers,
        "reference": {"lat_deg": lat, "lon_deg": lon, "alt_m": alt},
        "frame": errors.frame,
        "axes": {axis.name: _axis_json(axis) for axis in result.axes},
    }


def _fmt_pole(p: complex) -> str:
    return f"{p.real:.4f}{'+' if p.imag >= 0 else '-'}j{abs(p.imag):.4f}"


def format_table(result: SessionCalibration) -> str:
    """The human-readable report."""
    from markovgps.core.gauss_markov_fit import X_1E  # scipy: imported lazily

    errors = result.errors
    grid = errors.grid
    lat, lon, alt = errors.reference
    pct = 100.0 * (result.axes[0].gm.ci_level if result.axes else 0.95)
    lines = [
        f"{result.epochs} fixes over {result.duration_s:.0f} s ({result.duration_s / 3600:.2f} h)"
        f" at {grid.dt_s:g} s; {grid.missing} missing slots, {grid.merged} merged, "
        f"{grid.off_grid} off-grid, {errors.outliers} outliers",
        f"reference ({errors.frame}): lat {lat:.8f} deg, lon {lon:.8f} deg, alt {alt:.3f} m",
        "",
        f"{'axis':<6}{'beta 1/s':>10}{f'{pct:.0f}% CI':>20}{'sigma_u m':>11}{f'{pct:.0f}% CI':>18}"
        f"{'tau* s':>9}{'2.146/b':>9}{'sigma_w':>9}{'white m':>9}",
    ]
    for a in result.axes:
        g = a.gm
        tau = f"{g.tau_star_s:.1f}" if g.tau_star_s is not None else "-"
        lines.append(
            f"{a.name:<6}{g.beta_per_s:>10.5f}"
            f" {f'[{g.beta_ci_per_s[0]:.5f}, {g.beta_ci_per_s[1]:.5f}]':>19}"
            f"{g.sigma_u_m:>11.3f} {f'[{g.sigma_u_ci_m[0]:.2f}, {g.sigma_u_ci_m[1]:.2f}]':>17}"
            f"{tau:>9}{X_1E / g.beta_per_s:>9.1f}{g.sigma_w:>9.4f}{g.white_sigma_m:>9.3f}"
        )
    lines += [
        "",
        "sigma_w = 2 beta^(3/2) sigma_u (m s^-3/2); tau* measured at the 1/e crossing of the "
        "sample autocorrelation",
        "",
        f"{'axis':<6}{'AR period s':>12}{'FPE knee':>10}{'AIC min':>9}   dominant poles of "
        f"AR({result.axes[0].pole_order if result.axes else 10})",
    ]
    for a in result.axes:
        lines.append(
            f"{a.name:<6}{a.ar_period_s:>12g}{a.fpe_knee_order:>10}{a.aic_min_order:>9}   "
            + ", ".join(_fmt_pole(p) for p in a.dominant)
        )
    for a in result.axes:
        lines.extend(f"warning ({a.name}): {w}" for w in a.warnings)
    return "\n".join(lines)


class _Progress:
    """One updating status line on stderr, shown only when stderr is a terminal."""

    def __init__(self, stream: TextIO) -> None:
        self.stream = stream
        self.active = stream.isatty()

    def show(self, text: str) -> None:
        if self.active:
            self.stream.write(f"\r\x1b[Kcalibrate: {text}")
            self.stream.flush()

    def done(self) -> None:
        if self.active:
            self.stream.write("\r\x1b[K")
            self.stream.flush()


def run(args: argparse.Namespace) -> int:
    """Run ``markovgps calibrate``; returns the exit status."""
    # The computation imports scipy; keep it off `markovgps --help` and the daemon's path.
    from markovgps.core.calibration import (
        calibrate_session,
        error_series,
    )

    progress = _Progress(sys.stderr)
    try:
        progress.show(f"reading {args.session}")
        fixes = load_fixes(args.session, args.duration_s)
        cut = WindowCut(window_of(args))
        fixes = [f for f in fixes if cut.keeps(f[0])]
        if not fixes:
            raise ProtocolError(f"{args.session}: no fixes with a time and a position")
        times, lats, lons, alts = zip(*fixes, strict=True)
        progress.show(f"{len(fixes)} fixes: error series")
        errors = error_series(
            times, lats, lons, alts, frame=args.frame, reference=args.reference, dt_s=args.dt_s
        )
        n_axes = len(errors.axes)
        result = calibrate_session(
            errors,
            max_order=args.max_order,
            pole_order=args.pole_order,
            ar_period_s=args.ar_period_s,
            ci_level=args.ci_level,
            on_axis=lambda i, name: progress.show(f"axis {name} ({i + 1}/{n_axes})"),
        )
        if args.plots is not None:
            progress.show("plots")
            from markovgps.daemon.commands.calibrate.plots import (
                write_plots,  # matplotlib is optional
            )

            for path in write_plots(result, args.plots):
                log.info("wrote %s", path)
    except MarkovGpsError as exc:
        progress.done()
        print(f"markovgps calibrate: {exc}", file=sys.stderr)
        return 1
    progress.done()
    if args.write_config is not None:
        try:
            write_config(result, args.write_config, args.motion)
        except (MarkovGpsError, OSError) as exc:
            print(f"markovgps calibrate: {exc}", file=sys.stderr)
            return 1
        log.info("wrote the configuration %s", args.write_config)
    if args.json:
        print(json.dumps(to_json(result), indent=2))
    else:
        print(format_table(result))
    return 0


#: Smallest white-noise sigma written to a configuration, m: a fit can find next to none,
#: and R must stay positive.
MIN_WHITE_SIGMA_M = 0.05


def write_config(result: SessionCalibration, path: Path, motion: str) -> None:
    """A complete daemon configuration: the defaults, the fitted error model per axis (and
    the fitted white noise as ``measurement.sigma_p_m``), and the motion model ``motion``.

    Needs the east/north/up frame: the daemon filters in east/north/up.
    """
    from dataclasses import replace

    from markovgps.core.models import ErrorModel
    from markovgps.daemon.config import (
        DEFAULTS,
        MOTION_PRESETS,
        MotionModel,
        dump_config,
        with_error_models,
    )

    if result.errors.frame != "enu":
        raise ProtocolError("--write-config needs the east/north/up frame (drop --frame ecef)")
    params = [axis.gm.params for axis in result.axes]
    cfg = with_error_models(DEFAULTS, [ErrorModel(p.beta_per_s, p.sigma_u_m) for p in params])
    white = [max(MIN_WHITE_SIGMA_M, p.white_sigma_m) for p in params]
    sigma_p = (white[0], white[1], white[2])
    cfg = replace(
        cfg,
        motion=MOTION_PRESETS[MotionModel(motion)],
        measurement=replace(cfg.measurement, sigma_p_m=sigma_p),
    )
    header = (
        f"# markovgps configuration written by `markovgps calibrate` from {result.epochs}"
        f" epochs ({result.duration_s / 3600.0:.1f} h).\n"
        "# Every key is present; see config/markovgps.toml for what each one means.\n\n"
    )
    path.write_text(header + dump_config(cfg), encoding="utf-8")
