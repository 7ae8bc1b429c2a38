"""``markovgps calibrate SESSION``: the paper's error analysis of a static session.

Reads the fixes of a stationary receiver, takes their mean (or median) as the reference, and
per axis (east/north/up, or ECEF x/y/z with ``--frame ecef``) fits the second-order
Gauss-Markov error model and scans AR(1..20) (the paper's analysis), then fits the
multi-scale error on the structure function (:mod:`markovgps.core.error_structure`: single
GM2 against slow GM2 + fast GM1/GM2, chosen by AIC) and measures the receiver's steps.
Prints a table, or one JSON object with ``--json``; ``--plots DIR`` writes the figures as
PNG files; ``--write-config FILE`` writes a daemon configuration with the chosen components
(refusing to replace a file without ``--force``). The computation is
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
from typing import TYPE_CHECKING

from markovgps.core.errors import MarkovGpsError, ProtocolError, TooShortError
from markovgps.daemon.commands.progress import Progress
from markovgps.daemon.tracking.window import WindowCut, add_window_arguments, window_of
from markovgps.drivers.epoch import Epoch
from markovgps.drivers.sources.uri import DEVICE_FOLDER

if TYPE_CHECKING:  # the computation (scipy) is imported by run(), not by `markovgps --help`
    from markovgps.core.calibration import AxisCalibration, SessionCalibration
    from markovgps.core.error_structure import Estimate, MultiScaleFit, StructureFit
    from markovgps.daemon.config import ErrorAxisConfig

log = logging.getLogger(__name__)

Fix = tuple[float, float, float, float]  # time_s, lat_deg, lon_deg, alt_m
CSV_COLUMNS = ("time_s", "lat_deg", "lon_deg", "alt_m")
#: The raw fixes of ``markovgps replay --out X.csv``: calibration uses the receiver's own.
REPLAY_CSV_COLUMNS = ("time_s", "raw_lat_deg", "raw_lon_deg", "raw_alt_m")
#: The AR pole order shown by default (or the maximum order, when lower).
DEFAULT_POLE_ORDER = 10


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``markovgps calibrate``."""
    from markovgps.daemon.tracking.session import add_nav_argument

    add_nav_argument(parser)
    parser.add_argument(
        "session",
        help="the static session: a CSV file (columns time_s,lat_deg,lon_deg,alt_m, or the "
        "raw_* columns of `replay --out X.csv`), a receiver log or recording (.gz too), or a "
        "device URI",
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
        "--pole-order",
        type=int,
        default=None,
        help=f"AR order whose poles are shown (default: {DEFAULT_POLE_ORDER}, or --max-order "
        "when lower)",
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
        help="write a complete daemon configuration with the fitted error components "
        "(east/north/up: the multi-scale ones when they win, and the steps) and the white "
        "noise as measurement.sigma_p_m, never below the normal 1-epoch step / 4.65; an "
        "existing FILE is kept unless --force",
    )
    parser.add_argument(
        "--force", action="store_true", help="let --write-config replace an existing file"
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


def _csv_columns(path: Path, header: Sequence[str]) -> tuple[int, int, int, int]:
    """Indices of (time, lat, lon, alt) in a CSV header: the raw fixes of a replay export,
    else the plain columns; ProtocolError naming what is expected when neither is there."""
    names = [cell.strip() for cell in header]
    for wanted in (REPLAY_CSV_COLUMNS, CSV_COLUMNS):
        if all(name in names for name in wanted):
            t, lat, lon, alt = (names.index(name) for name in wanted)
            return t, lat, lon, alt
    raise ProtocolError(
        f"{path}: a CSV session needs the columns {', '.join(CSV_COLUMNS)} (or those of "
        f"`markovgps replay --out X.csv`: {', '.join(REPLAY_CSV_COLUMNS)}); its header has "
        f"{', '.join(names)}"
    )


def _is_header(row: Sequence[str]) -> bool:
    try:
        float(row[0])
    except ValueError:
        return True
    return False


def _read_csv(path: Path) -> list[Fix]:
    """Fixes of a CSV file; '#' comments are allowed, bad rows counted and skipped.

    With a header line the columns are found by name (:data:`CSV_COLUMNS`, or the raw
    fixes of a replay export, :data:`REPLAY_CSV_COLUMNS`); without one the first four
    columns are time_s, lat_deg, lon_deg, alt_m. A row whose position cells are empty (a
    replay epoch without a fix) is counted apart from malformed ones.
    """
    fixes: list[Fix] = []
    bad = empty = 0
    columns: tuple[int, int, int, int] | None = None
    with path.open(newline="", encoding="utf-8", errors="replace") as handle:
        for row in csv.reader(handle):
            if not row or row[0].lstrip().startswith("#"):
                continue
            if columns is None:
                if _is_header(row):
                    columns = _csv_columns(path, row)
                    continue
                columns = (0, 1, 2, 3)
            cells = [row[i].strip() if i < len(row) else "" for i in columns]
            if not all(cells[1:]):
                empty += 1
                continue
            try:
                values = tuple(float(cell) for cell in cells)
            except ValueError:
                bad += 1
                continue
            if not all(math.isfinite(v) for v in values):
                bad += 1
                continue
            fixes.append((values[0], values[1], values[2], values[3]))
    if bad:
        log.warning("%s: skipped %d malformed rows", path, bad)
    if empty:
        log.info("%s: %d rows without a position", path, empty)
    return fixes


def _fix_of(epoch: Epoch) -> Fix | None:
    """(time_s, lat, lon, height) of an epoch with a position, a time and a height."""
    height = epoch.height_m
    if not epoch.has_position or epoch.time_s is None or height is None:
        return None
    assert epoch.lat_deg is not None and epoch.lon_deg is not None
    return (epoch.time_s, epoch.lat_deg, epoch.lon_deg, height)


def _read_session(
    session: str,
    duration_s: float | None,
    progress: Progress | None = None,
    nav: str | None = None,
) -> list[Fix]:
    """Fixes of a recorded file or a device URI through the tracking layer (no filter),
    until the source ends, ``duration_s`` passes, or Ctrl-C; ``progress`` shows how far
    (the share of a file read, or of ``duration_s``; else the count)."""
    import time

    from markovgps.daemon.tracking.fix import SmoothedFix
    from markovgps.daemon.tracking.session import open_session
    from markovgps.daemon.tracking.stream import FixStream

    source = open_session(session, nav)
    stream = FixStream(source)
    stream.open()
    start_s = time.monotonic()
    fixes: list[Fix] = []
    unusable = 0
    for output in stream.run(duration_s=duration_s):
        if isinstance(output, SmoothedFix):
            fix = _fix_of(output.raw)
            if fix is not None:
                fixes.append(fix)
            else:
                unusable += output.raw.has_position
        if progress is not None and progress.due():
            share = source.fraction_done
            if duration_s is not None and duration_s > 0:
                share = min(1.0, (time.monotonic() - start_s) / duration_s)
            progress.update(len(fixes), share)
    if stream.interrupted:
        log.info("%s: stopped by Ctrl-C; calibrating what was read", session)
    if unusable:
        log.warning("%s: skipped %d fixes without a date/time or an altitude", session, unusable)
    return fixes


def load_fixes(
    session: str,
    duration_s: float | None = None,
    progress: Progress | None = None,
    nav: str | None = None,
) -> Sequence[Fix]:
    """The fixes (time_s, lat_deg, lon_deg, alt_m) of a session file or device URI.

    A ``.csv`` file is read as CSV; other files and device URIs go through the tracking
    layer (:class:`markovgps.daemon.tracking.stream.FixStream`, no filter) until the source
    ends, ``duration_s`` passes, or Ctrl-C.
    """
    path = Path(session)
    # a device URI (serial:, usb:, tcp://, gpsd://, replay:, sim:) or a bare /dev/ path
    if not path.is_file() and ":" not in session and not session.startswith(DEVICE_FOLDER):
        raise ProtocolError(f"{session}: not a file (and not a device URI)")
    if path.is_file() and path.suffix.lower() == ".csv":
        return _read_csv(path)
    return _read_session(session, duration_s, progress, nav)


def _pair(values: tuple[float, float]) -> list[float]:
    return [values[0], values[1]]


def _axis_json(axis: AxisCalibration) -> dict[str, object]:
    from markovgps.core.gauss_markov_fit import X_1E, ci_determined  # scipy: imported lazily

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
        "beta_ci_determined": ci_determined(gm.beta_ci_per_s),
        "sigma_u_ci_determined": ci_determined(gm.sigma_u_ci_m),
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
        "structure": {
            axis.name: _structure_json(fit)
            for axis, fit in zip(result.axes, result.structure, strict=True)
        },
    }


def _fit_json(fit: StructureFit) -> dict[str, object]:
    return {
        "model": fit.model,
        "aic": fit.aic,
        "chi2": fit.chi2,
        "dof": fit.dof,
        "rms_log": fit.rms_log,
        "fast_order": fit.components.fast_order if fit.model != "gm2" else None,
        "estimates": {
            e.name: {"value": e.value, "ci": None if e.ci is None else _pair(e.ci)}
            for e in fit.estimates
        },
    }


def _structure_json(fit: MultiScaleFit) -> dict[str, object]:
    steps = fit.steps
    sf = fit.structure
    return {
        "chosen": fit.chosen.model,
        "fits": [_fit_json(f) for f in fit.fits],
        "lags_s": sf.lags_s.tolist(),
        "structure_m2": sf.d_m2.tolist(),
        "steps": {
            "normal_step_m": steps.step_1s_m,
            "white_floor_m": steps.white_floor_m,
            "window_s": steps.window_s,
            "count": steps.count,
            "step_sigma_m": steps.step_sigma_m,
            "step_interval_s": steps.step_interval_s,
        },
        "warnings": list(fit.warnings),
    }


def _fmt_pole(p: complex) -> str:
    return f"{p.real:.4f}{'+' if p.imag >= 0 else '-'}j{abs(p.imag):.4f}"


def _fmt_ci(ci: tuple[float, float] | None, digits: int) -> str:
    """``[low, high]``, or ``not determined`` (see ``gauss_markov_fit.ci_determined``)."""
    from markovgps.core.gauss_markov_fit import ci_determined

    if ci is None or not ci_determined(ci):
        return "not determined"
    return f"[{ci[0]:.{digits}f}, {ci[1]:.{digits}f}]"


def _fmt_estimate(e: Estimate) -> str:
    ci = "not determined" if e.ci is None else f"[{e.ci[0]:.4g}, {e.ci[1]:.4g}]"
    return f"{e.name} {e.value:.4g} {ci}"


def format_structure(result: SessionCalibration) -> list[str]:
    """The multi-scale part of the report: every model's fit, the chosen components, steps."""
    if not result.structure:
        return []
    sf = result.structure[0].structure
    pct = 100.0 * result.structure[0].chosen.ci_level
    lines = [
        "",
        f"error structure: D(tau) = E[(e(t+tau) - e(t))^2] at {sf.lags.size} log-spaced lags, "
        f"{sf.lags_s[0]:g} s .. {sf.lags_s[-1]:g} s; AIC = generalised chi2 + 2 p (lower wins)",
        f"{'axis':<6}{'model':<10}{'AIC':>10}{'chi2/dof':>14}{'rms log':>9}",
    ]
    for axis, fit in zip(result.axes, result.structure, strict=True):
        for f in fit.fits:
            mark = "  <- chosen" if f is fit.chosen else ""
            lines.append(
                f"{axis.name:<6}{f.model:<10}{f.aic:>10.1f}{f'{f.chi2:.1f}/{f.dof}':>14}"
                f"{f.rms_log:>9.3f}{mark}"
            )
    lines.append(f"chosen components ({pct:.0f}% CI); fast_tau_s is the 1/e time:")
    for axis, fit in zip(result.axes, result.structure, strict=True):
        order = (
            f" (fast order {fit.chosen.components.fast_order})" if fit.chosen.model != "gm2" else ""
        )
        lines.append(f"{axis.name:<6}{fit.chosen.model}{order}")
        lines.extend(f"        {_fmt_estimate(e)}" for e in fit.chosen.estimates)
    lines += [
        "steps: normal = 0.999 quantile of |1-epoch increment|; white floor = normal / 4.65",
        f"{'axis':<6}{'normal m':>10}{'floor m':>9}{'steps':>7}{'window s':>10}{'sigma m':>9}"
        f"{'every s':>9}",
    ]
    for axis, fit in zip(result.axes, result.structure, strict=True):
        st = fit.steps
        sig = "-" if st.step_sigma_m is None else f"{st.step_sigma_m:.3f}"
        every = "-" if st.step_interval_s is None else f"{st.step_interval_s:.0f}"
        lines.append(
            f"{axis.name:<6}{st.step_1s_m:>10.3f}{st.white_floor_m:>9.3f}{st.count:>7}"
            f"{st.window_s:>10g}{sig:>9}{every:>9}"
        )
    for axis, fit in zip(result.axes, result.structure, strict=True):
        lines.extend(f"warning ({axis.name}): {w}" for w in fit.warnings)
    return lines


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
            f" {_fmt_ci(g.beta_ci_per_s, 5):>19}"
            f"{g.sigma_u_m:>11.3f} {_fmt_ci(g.sigma_u_ci_m, 2):>17}"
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
    lines.extend(format_structure(result))
    return "\n".join(lines)


def _too_short_hint(exc: TooShortError, args: argparse.Namespace) -> str:
    """The flag to change when the session is too short for the AR scan."""
    if exc.max_order is None:
        return ""
    return f"; lower --max-order (now {args.max_order}), or give a longer session" + (
        "" if args.ar_period_s is not None else " (or a shorter --ar-period-s)"
    )


def run(args: argparse.Namespace) -> int:
    """Run ``markovgps calibrate``; returns the exit status."""
    # The computation imports scipy; keep it off `markovgps --help` and the daemon's path.
    from markovgps.core.calibration import (
        calibrate_session,
        error_series,
    )

    if args.write_config is not None and args.write_config.exists() and not args.force:
        print(
            f"markovgps calibrate: {args.write_config} exists; not replaced (--force replaces it)",
            file=sys.stderr,
        )
        return 1
    pole_order = args.pole_order
    if pole_order is None:
        pole_order = min(DEFAULT_POLE_ORDER, args.max_order)
    progress = Progress("calibrate", sys.stderr, unit="fixes")
    try:
        progress.show(f"reading {args.session}")
        fixes = load_fixes(args.session, args.duration_s, progress, args.nav)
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
            pole_order=pole_order,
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
    except TooShortError as exc:
        progress.done()
        print(f"markovgps calibrate: {exc}{_too_short_hint(exc, args)}", file=sys.stderr)
        return 1
    except MarkovGpsError as exc:
        progress.done()
        print(f"markovgps calibrate: {exc}", file=sys.stderr)
        return 1
    progress.done()
    if args.write_config is not None:
        try:
            write_config(result, args.write_config, args.motion, args.session, force=args.force)
        except (MarkovGpsError, OSError) as exc:
            print(f"markovgps calibrate: {exc}", file=sys.stderr)
            return 1
        log.info("wrote the configuration %s", args.write_config)
    if args.json:
        print(json.dumps(to_json(result), indent=2))
    else:
        print(format_table(result))
    return 0


#: Smallest white-noise sigma written to a configuration, m: R must stay positive. The
#: floor that matters comes from the data (the receiver's normal step, see
#: :func:`markovgps.core.error_structure.measure_steps`).
MIN_WHITE_SIGMA_M = 0.01


def _error_axis(axis: AxisCalibration, fit: MultiScaleFit | None) -> tuple[ErrorAxisConfig, float]:
    """The error components of one axis and its white sigma (m, floored), for the file.

    The chosen multi-scale components when the multi-scale model wins, else the paper's
    single-GM2 fit (as before); the steps' size and interval whenever steps were found.
    """
    from markovgps.daemon.config import ErrorAxisConfig, single_gm2_axis

    gm = axis.gm
    if fit is None:
        return single_gm2_axis(gm.beta_per_s, gm.sigma_u_m), max(
            MIN_WHITE_SIGMA_M, gm.white_sigma_m
        )
    comp = fit.chosen.components
    steps = fit.steps
    if comp.fast_tau_s is None:
        config = single_gm2_axis(gm.beta_per_s, gm.sigma_u_m)
        white = gm.white_sigma_m
    else:
        config = ErrorAxisConfig(
            beta_per_s=comp.beta_per_s,
            sigma_u_m=comp.sigma_u_m,
            fast_tau_s=comp.fast_tau_s,
            fast_sigma_m=comp.fast_sigma_m,
            fast_order=comp.fast_order,
        )
        white = comp.white_sigma_m
    if steps.step_sigma_m is not None:
        from dataclasses import replace

        config = replace(
            config, step_sigma_m=steps.step_sigma_m, step_interval_s=steps.step_interval_s
        )
    return config, max(MIN_WHITE_SIGMA_M, white, steps.white_floor_m)


def _device_lines(session: str, default_uri: str) -> str:
    """The ``[device]`` uri of the written file: the device URI that was read; for a file, a
    commented choice (the daemon then opens the built-in default until one is made)."""
    from markovgps.daemon.toml_schema import literal

    path = Path(session)
    if not path.is_file():
        return f"uri = {literal(session)}\n"
    full = path.resolve()
    lines = [
        f"# `markovgps calibrate` read the file {full}, not a device: choose the receiver.",
        f"# Until uri is set the daemon opens the built-in default, {default_uri}",
        "# (the link systemd/99-markovgps.rules makes). For example:",
        '# uri = "serial:/dev/ttyUSB0?baud=9600"',
    ]
    if path.suffix.lower() != ".csv":
        lines.append(f"# uri = {literal('replay:' + str(full))}  (the calibrated session)")
    return "\n".join(lines) + "\n"


def write_config(
    result: SessionCalibration, path: Path, motion: str, session: str, *, force: bool = False
) -> None:
    """A complete daemon configuration: the defaults, the source ``session`` as the device,
    the fitted error components per axis, the white noise as ``measurement.sigma_p_m``
    (never below the receiver's normal step / 4.65), and the motion model ``motion``
    (by its name alone). Refuses to replace an existing ``path`` unless ``force``.

    Needs the east/north/up frame: the daemon filters in east/north/up.
    """
    from dataclasses import replace

    from markovgps.daemon.config import (
        DEFAULTS,
        MOTION_PRESETS,
        MotionModel,
        dump_config,
        with_error_axes,
    )

    if result.errors.frame != "enu":
        raise ProtocolError("--write-config needs the east/north/up frame (drop --frame ecef)")
    if path.exists() and not force:
        raise ProtocolError(f"{path} exists; not replaced (--force replaces it)")
    structure: list[MultiScaleFit | None] = list(result.structure) or [None] * len(result.axes)
    axes, white = zip(
        *(_error_axis(a, f) for a, f in zip(result.axes, structure, strict=True)), strict=True
    )
    cfg = with_error_axes(DEFAULTS, axes)
    cfg = replace(
        cfg,
        motion=MOTION_PRESETS[MotionModel(motion)],
        measurement=replace(cfg.measurement, sigma_p_m=(white[0], white[1], white[2])),
    )
    chosen = ", ".join(
        f"{a.name} {f.chosen.model if f is not None else 'gm2'}"
        for a, f in zip(result.axes, structure, strict=True)
    )
    header = (
        f"# markovgps configuration written by `markovgps calibrate` from {result.epochs}"
        f" epochs ({result.duration_s / 3600.0:.1f} h) of {session}.\n"
        f"# Error models: {chosen}.\n"
        "# Every key is present (device.uri when a device was read); see config/markovgps.toml\n"
        "# for what each one means.\n\n"
    )
    text = dump_config(cfg)
    from markovgps.daemon.toml_schema import literal

    default_uri = f"uri = {literal(cfg.device.uri)}\n"
    if default_uri not in text:  # pragma: no cover - dump_config's form changed
        raise ProtocolError("cannot place the device in the written configuration")
    text = text.replace(default_uri, _device_lines(session, cfg.device.uri), 1)
    path.write_text(header + text, encoding="utf-8")
