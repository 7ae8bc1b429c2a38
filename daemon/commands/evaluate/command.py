"""``markovgps evaluate SESSION --truth TRUTH``: how good the served fixes are, and their sigmas.

SESSION is a file or a device URI, as for ``replay``; TRUTH one of the forms of
:mod:`markovgps.daemon.tracking.truth` (a ``.pos``, a GGA log, a CSV, ``fix:LAT,LON,HAE``,
``ecef:X,Y,Z``, ``mean``, ``mean:FILE``); a simulator (``sim:``) needs none. The session goes
through the daemon's own filter (``--config``) and the RTS smoother; raw, filtered, smoothed
and the running mean of the raw fixes are scored side by side (:mod:`.report`): RMS per
axis and horizontal, horizontal percentiles and the worst epoch, NEES and the share of
epochs inside the 68 % and 95 % regions, and issue 9's "never worse than raw" verdicts.
``--start``/``--end`` evaluate a window (the filter starts at its start). ``--json`` prints
one JSON object; ``--plots DIR`` writes error-against-time plots with the +-1.96-sigma band
and the horizontal track (matplotlib, optional).

Exit status: 0; 2 when the session or the truth cannot be read; 78 for an invalid
configuration.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from markovgps.core.errors import MarkovGpsError
from markovgps.daemon.config import (
    EX_CONFIG,
    ConfigInvalidError,
    add_config_file_argument,
    load_daemon_config,
)
from markovgps.daemon.tracking.session import add_nav_argument
from markovgps.daemon.tracking.window import add_window_arguments, window_of


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``markovgps evaluate``."""
    parser.add_argument("session", help="a session file (.pos, NMEA, gpsd .log, recording) or URI")
    parser.add_argument(
        "--truth",
        default=None,
        metavar="TRUTH",
        help="FILE (.pos, GGA, CSV), fix:LAT,LON,HAE, ecef:X,Y,Z, mean or mean:FILE "
        "(a sim: source knows its own)",
    )
    add_config_file_argument(parser)
    add_window_arguments(parser)
    add_nav_argument(parser)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument(
        "--plots", metavar="DIR", type=Path, default=None, help="write the plots into DIR"
    )
    parser.add_argument(
        "--max-epochs",
        metavar="N",
        type=int,
        default=None,
        help="stop after N epochs (needed for sim:)",
    )


def _error(text: str) -> int:
    print(f"markovgps evaluate: {text}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    """Evaluate, print and plot (see the module docstring)."""
    from .report import json_object, text_lines
    from .session import evaluate_session

    try:
        cfg = load_daemon_config(args.config)
    except ConfigInvalidError as err:
        print(f"markovgps evaluate: {err}", file=sys.stderr)
        return EX_CONFIG
    if args.max_epochs is not None and args.max_epochs < 1:
        return _error(f"--max-epochs {args.max_epochs}: need at least 1")
    window = window_of(args)
    try:
        result = evaluate_session(
            args.session,
            args.truth,
            cfg,
            window=window,
            max_epochs=args.max_epochs,
            nav=args.nav,
        )
    except MarkovGpsError as exc:
        return _error(str(exc))
    except OSError as exc:
        return _error(f"{exc.filename or args.session}: {exc.strerror or exc}")
    ev = result.evaluation
    if args.json:
        obj = json_object(ev)
        obj["session"] = args.session
        obj["window"] = window.describe() if window.bounded else None
        obj["smoothing_error"] = result.smoothing_error
        print(json.dumps(obj, indent=1))
    else:
        print(f"session: {args.session}")
        if window.bounded:
            print(f"window: {window.describe()}")
        for line in text_lines(ev):
            print(line)
        if result.smoothing_error is not None:
            print(f"smoothing: failed ({result.smoothing_error})")
        print(result.counters.summary())
    if args.plots is not None:
        from markovgps.daemon.commands.plotting import PlotsUnavailableError

        from .plots import write_plots

        try:
            written = write_plots(ev, args.plots)
        except PlotsUnavailableError as exc:
            return _error(str(exc))
        except OSError as exc:
            return _error(f"{args.plots}: {exc.strerror or exc}")
        for path in written:
            print(f"plot: {path}", file=sys.stderr)
    return 0
