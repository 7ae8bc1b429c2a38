"""One session through the daemon's filter and the smoother, scored against a truth.

:func:`evaluate_session` is what ``markovgps evaluate`` and ``bench/real_sessions.py`` run:
the session (a file or a device URI) through :class:`~markovgps.daemon.commands.replay.
session.SessionReplay` (the daemon's own decoder and filter, the epochs of the time window
only), the RTS smoother over the filter's own steps, then the truth read
(:func:`markovgps.daemon.tracking.truth.load_truth`; ``None`` for a simulator's own) and every
series scored (:func:`.report.evaluate_rows`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from markovgps.core.errors import MarkovGpsError
from markovgps.daemon.commands.replay.session import ReplayRow, SessionReplay
from markovgps.daemon.commands.replay.smoother import smooth_rows
from markovgps.daemon.config import Config
from markovgps.daemon.tracking.fix_filter import FilterCounters
from markovgps.daemon.tracking.truth import Truth, TruthError, load_truth
from markovgps.daemon.tracking.window import TimeWindow, WindowCut

from .report import Evaluation, evaluate_rows, raw_positions

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True, eq=False)
class SessionEvaluation:
    """An :class:`Evaluation` with the rows it scored, what the filter did, and why there
    is no smoothed series when there is none (``smoothing_error``)."""

    evaluation: Evaluation
    rows: list[ReplayRow]
    counters: FilterCounters
    smoothing_error: str | None


def evaluate_session(
    session: str,
    truth_spec: str | None,
    cfg: Config,
    *,
    window: TimeWindow | None = None,
    max_epochs: int | None = None,
    smooth: bool = True,
    nav: str | None = None,
) -> SessionEvaluation:
    """Replay, smooth and score ``session`` (see the module docstring).

    ``truth_spec`` None takes the source's own truth (the simulator); ``nav`` a RINEX
    observation file's navigation file. Raises
    MarkovGpsError (a subclass naming the problem) for a session or truth that cannot be
    read and for a source that never ends without ``max_epochs``.
    """
    from markovgps.daemon.tracking.build import filter_from_config
    from markovgps.daemon.tracking.session import never_ends, session_uri
    from markovgps.drivers.sources import open_source

    uri = session_uri(session, nav)
    if max_epochs is None and never_ends(uri):
        raise MarkovGpsError(f"{uri}: this source never ends; give --max-epochs")
    source = open_source(uri)
    fix_filter = filter_from_config(cfg)
    keep = None if window is None or not window.bounded else WindowCut(window).keeps
    replay = SessionReplay(
        source,
        fix_filter,
        max_epochs=max_epochs,
        record_steps=smooth,
        keep=keep,
        gps_week=cfg.device.gps_week,
    )
    if truth_spec is None and not source.has_truth:
        raise TruthError(f"{uri}: give --truth (this source does not know its true position)")
    replay.open()
    rows = list(replay.rows())
    if not rows:
        raise MarkovGpsError(f"{uri}: no epoch" + ("" if window is None else " in the window"))
    smoothing_error = None
    if smooth:
        try:
            rows = list(smooth_rows(fix_filter.bank.design, rows, replay.row_steps, replay.steps))
        except (np.linalg.LinAlgError, ValueError, ArithmeticError) as err:
            smoothing_error = f"{type(err).__name__}: {err}"
            log.warning("%s: the RTS smoother failed (%s); no smoothed series", uri, err)
    truth: Truth | None = None
    if truth_spec is not None:
        first = next((r.time_s for r in rows if r.time_s is not None), None)
        truth = load_truth(truth_spec, session_start_s=first, own_positions=raw_positions(rows))
    return SessionEvaluation(evaluate_rows(rows, truth), rows, fix_filter.counters, smoothing_error)
