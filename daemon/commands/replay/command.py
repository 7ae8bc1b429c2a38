"""``markovgps replay SESSION``: the daemon's pipeline over a recorded session, offline.

SESSION is a file (a gpsd ``.log``, a plain capture or one of our recordings) or a device
URI (``replay:PATH``, ``sim:?seed=1``, any live device). Replays and the simulator run as
fast as they can (their ``speed`` is set to ``inf``); a source that never ends (``sim:``,
a looping replay) needs ``--max-epochs``; a live one runs until ``--max-epochs`` or Ctrl-C.

Every epoch is filtered by the daemon's own FixFilter with the configuration
(``--config``, as the daemon resolves it), so replay and live cannot differ. ``--smooth``
adds the fixed-interval (RTS) smoothed fixes (:mod:`.smoother`). ``--out FILE``
writes every epoch in the format the suffix names (.csv, .gpx, .jsonl; see
:mod:`.export`). The summary (:mod:`.summary`) goes to stdout; progress
goes to stderr when it is a terminal.

Files may be gzip-compressed (read as they are). Several files, or a quoted glob, replay as
one session: a rotated recording's parts (``s.0000.rec s.0001.rec``, or ``'s.*.rec'``).

Exit status: 0, 1 when the session gives no epoch at all, 2 when the session cannot be read
or the output not written, 78 for an invalid configuration.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING

from markovgps.core.errors import MarkovGpsError
from markovgps.daemon.commands.progress import Progress
from markovgps.daemon.config import (
    EX_CONFIG,
    ConfigInvalidError,
    add_config_file_argument,
    load_daemon_config,
)
from markovgps.daemon.tracking.session import add_nav_argument, never_ends, session_uri
from markovgps.daemon.tracking.window import WindowCut, add_window_arguments, window_of

if TYPE_CHECKING:
    from markovgps.daemon.commands.replay.session import ReplayRow


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``markovgps replay``."""
    add_nav_argument(parser)
    parser.add_argument(
        "session",
        nargs="+",
        help="gpsd .log, plain capture, markovgps recording (.gz too), or a device URI; "
        "several recordings, or a quoted glob, replay as one session (a rotated recording)",
    )
    add_config_file_argument(parser)
    parser.add_argument(
        "--smooth", action="store_true", help="add the RTS-smoothed fixes (fixed interval)"
    )
    parser.add_argument(
        "--out",
        metavar="FILE",
        type=Path,
        default=None,
        help="write every epoch: .csv, .gpx or .jsonl",
    )
    parser.add_argument(
        "--max-epochs",
        metavar="N",
        type=int,
        default=None,
        help="stop after N epochs (needed for sources that never end, e.g. sim:)",
    )
    add_window_arguments(parser)


def _row_time(row: ReplayRow) -> str:
    """The row's time as the progress line's note."""
    from markovgps.daemon.service.gpsd_json import iso8601_ms

    return "" if row.time_s is None else iso8601_ms(row.time_s)


def _error(text: str, status: int = 2) -> int:
    print(f"markovgps replay: {text}", file=sys.stderr)
    return status


def run(args: argparse.Namespace) -> int:
    """Replay, filter, smooth, write and summarise (see the module docstring)."""
    from markovgps.daemon.commands.replay.export import format_of, write_rows
    from markovgps.daemon.commands.replay.session import SessionReplay
    from markovgps.daemon.commands.replay.smoother import smooth_rows
    from markovgps.daemon.commands.replay.summary import SessionSummary
    from markovgps.daemon.tracking.build import filter_from_config
    from markovgps.drivers.sources import open_source

    try:
        cfg = load_daemon_config(args.config)
    except ConfigInvalidError as err:
        print(f"markovgps replay: {err}", file=sys.stderr)
        return EX_CONFIG
    out: Path | None = args.out
    try:
        if out is not None:
            format_of(out)
        uri = session_uri(args.session, args.nav)
        if args.max_epochs is None and never_ends(uri):
            raise MarkovGpsError(f"{uri}: this source never ends; give --max-epochs")
        if args.max_epochs is not None and args.max_epochs < 1:
            raise MarkovGpsError(f"--max-epochs {args.max_epochs}: need at least 1")
        source = open_source(uri)
        fix_filter = filter_from_config(cfg)
        window = window_of(args)
        replay = SessionReplay(
            source,
            fix_filter,
            max_epochs=args.max_epochs,
            record_steps=args.smooth,
            keep=WindowCut(window).keeps if window.bounded else None,
            gps_week=cfg.device.gps_week,
        )
        replay.open()
    except MarkovGpsError as exc:
        return _error(str(exc))
    progress = Progress("replay", sys.stderr)
    # a replayed file knows the share read (percentage and ETA); other sources: counts
    rows: Iterable[ReplayRow] = progress.track(
        replay.rows(), lambda: source.fraction_done, _row_time
    )
    if args.smooth:
        collected = list(rows)
        # the model the filter has at the end: the configured one, or what it learned
        design = fix_filter.bank.design
        rows = smooth_rows(design, collected, replay.row_steps, replay.steps)
    summary = SessionSummary()
    rows = summary.observe(rows)
    try:
        if out is not None:
            write_rows(rows, out, smooth=args.smooth, truth=source.has_truth, name=str(uri))
        else:
            for _ in rows:
                pass
    except OSError as exc:
        return _error(f"{out}: {exc.strerror or exc}")
    except MarkovGpsError as exc:
        return _error(str(exc))
    if summary.epochs == 0:
        d = replay.decoder_counters
        return _error(
            f"{uri}: no epoch decoded ({d.bytes_discarded} bytes discarded, "
            f"{d.bad_checksums} bad checksums)",
            status=1,
        )
    print(f"session: {uri}")
    for line in summary.lines():
        print(line)
    d, c = replay.decoder_counters, fix_filter.counters
    print(c.summary())
    print(f"decoder: {d.bytes_discarded} bytes discarded, {d.bad_checksums} bad checksums")
    if replay.interrupted:
        print("interrupted: true")
    return 0
