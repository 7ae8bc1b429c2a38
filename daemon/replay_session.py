"""The daemon's pipeline without sockets: a recorded session through decoder and filter.

:class:`SessionReplay` reads a source (a replayed file, the simulator, or any device URI)
as fast as it delivers, decodes it with the daemon's :class:`StreamDecoder` and filters
every epoch with the daemon's own :class:`~markovgps.daemon.fix_filter.FixFilter` (built by
:func:`markovgps.daemon.service.make_filter`), so a replay gives exactly the fixes the
daemon would serve. Each epoch becomes one :class:`ReplayRow`: the receiver's fix, the
filter's fix and 1-sigma figures, and the true position when the source knows it (sim).

With ``record_steps`` every Kalman step is kept as a :class:`FilterStep` (dt, the
measurement vector z, its variances R, and the frame z is in), as the filter fed them to
its engine, for the fixed-interval smoother (:mod:`.session_smoother`). The FixFilter has
no hook for this; :class:`_StepTap` wraps its engine's ``step`` and records each call.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from markovgps.core.errors import EndOfSourceError
from markovgps.core.frames import LocalFrame
from markovgps.core.kalman import StepReport
from markovgps.core.tracker import TrackerStep
from markovgps.drivers.decoder import DecoderCounters, StreamDecoder
from markovgps.drivers.epoch import Epoch
from markovgps.drivers.sources.base import ByteSource, Chunk, EpochSource

from .fix_filter import FixFilter, SmoothedFix, _height_m

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
Truth = Callable[[float], tuple[float, float, float] | None]

READ_TIMEOUT_S = 0.25


@dataclass(frozen=True, slots=True)
class ReplayRow:
    """One epoch of a replay.

    ``raw_*``: the receiver's fix (height as the filter uses it: ellipsoidal when the
    receiver gave it or a geoid separation, else MSL). ``lat_deg``/``lon_deg``/``alt_m``:
    the fix the daemon publishes (the filter's when ``filtered``, else the receiver's);
    ``sigma_*_m`` the filter's 1-sigma (None when not filtered; ``sigma_u_m`` None for a
    2-D fix). ``smooth_*``: the RTS-smoothed fix (only after smoothing). ``true_*``: the
    simulator's truth. Degrees, metres, POSIX seconds.
    """

    time_s: float | None
    mode: int
    filtered: bool
    gated: bool
    raw_lat_deg: float | None
    raw_lon_deg: float | None
    raw_alt_m: float | None
    lat_deg: float | None
    lon_deg: float | None
    alt_m: float | None
    sigma_e_m: float | None = None
    sigma_n_m: float | None = None
    sigma_u_m: float | None = None
    smooth_lat_deg: float | None = None
    smooth_lon_deg: float | None = None
    smooth_alt_m: float | None = None
    smooth_sigma_e_m: float | None = None
    smooth_sigma_n_m: float | None = None
    smooth_sigma_u_m: float | None = None
    true_lat_deg: float | None = None
    true_lon_deg: float | None = None
    true_alt_m: float | None = None


@dataclass(frozen=True, slots=True, eq=False)
class FilterStep:
    """One step of the filter's bank: ``dt_s`` (s), ``z`` (6,) and ``r`` (6,) in the bank's
    row order (east pos, vel, north pos, vel, up pos, vel; NaN = absent; m, m/s, m^2,
    m^2/s^2), in the local ``frame``. ``accepted`` is False when the gate rejected it;
    ``restart`` True when the filter started afresh or reset its error state here."""

    dt_s: float
    z: FloatArray
    r: FloatArray
    accepted: bool
    restart: bool
    frame: LocalFrame | None
    #: the robust tracker's forward pass at this step (core/tracker.py), for its RTS
    forward: TrackerStep | None = None


class _StepTap:
    """Takes the place of the filter engine's ``step`` and records each call.

    FixFilter has no hook for its steps; this wraps ``fix_filter.engine.step`` (a plain
    KalmanBank or a self-calibrating AdaptiveFilter) on the instance, so what is recorded is
    exactly what the filter fed its engine, whichever engine it is.
    """

    def __init__(
        self,
        fix_filter: FixFilter,
        on_step: Callable[[float, FloatArray, FloatArray, StepReport | TrackerStep, bool], None],
    ) -> None:
        self._fix_filter = fix_filter
        self._engine = fix_filter.engine
        self._inner = fix_filter.engine.step
        self._on_step = on_step
        self._engine.step = self  # type: ignore[method-assign,assignment]

    def __call__(self, dt_s: float, z: FloatArray, r: FloatArray) -> StepReport | TrackerStep:
        fresh = not self._fix_filter.bank.started
        report = self._inner(dt_s, z, r)
        self._on_step(dt_s, z, r, report, fresh)
        return report


class SessionReplay:
    """A source through the daemon's decoder and filter; see the module docstring.

    ``max_epochs`` stops after that many epochs (None: at the end of the source, or at
    Ctrl-C for a live one). Call :meth:`open` (raises DeviceError), then iterate
    :meth:`rows` once; the source is closed when the rows end.
    """

    def __init__(
        self,
        source: ByteSource | EpochSource,
        fix_filter: FixFilter,
        *,
        max_epochs: int | None = None,
        record_steps: bool = False,
    ) -> None:
        self.source = source
        self.fix_filter = fix_filter
        self.max_epochs = max_epochs
        self.epochs = 0
        self.interrupted = False
        self.steps: list[FilterStep] = []
        #: With ``record_steps``, per row the index in :attr:`steps` of the step that
        #: produced its fix (None when no step did).
        self.row_steps: list[int | None] = []
        self._record = record_steps
        self.decoder = StreamDecoder(source.path)
        truth = getattr(source, "truth", None)
        self.truth: Truth | None = truth if callable(truth) else None
        self._resets = 0
        if record_steps:
            _StepTap(fix_filter, self._on_step)

    @property
    def decoder_counters(self) -> DecoderCounters:
        return self.decoder.counters

    def open(self) -> None:
        """Open the source (DeviceError when it cannot be) and set the decoder's date."""
        self.source.open()
        self.decoder = StreamDecoder(
            self.source.path, date_hint=getattr(self.source, "date_hint", None)
        )

    def rows(self) -> Iterator[ReplayRow]:
        """One row per epoch, in stream order, until the source ends or ``max_epochs``."""
        try:
            while not self._full():
                try:
                    item = self.source.read(READ_TIMEOUT_S)
                except EndOfSourceError:
                    break
                except KeyboardInterrupt:
                    log.info("%s: stopped by Ctrl-C", self.source.path)
                    self.interrupted = True
                    break
                if isinstance(item, Chunk):
                    yield from self._rows_of(self.decoder.feed(item.data, item.rx_time_s))
                elif item is not None:
                    yield from self._rows_of([item])
            yield from self._rows_of(self.decoder.flush())
        finally:
            self.source.close()

    def _full(self) -> bool:
        return self.max_epochs is not None and self.epochs >= self.max_epochs

    def _rows_of(self, reports: list[object]) -> Iterator[ReplayRow]:
        for report in reports:
            if isinstance(report, Epoch) and not self._full():
                self.epochs += 1
                steps_before = len(self.steps)
                fix = self.fix_filter.process(report)
                if self._record:
                    recorded = len(self.steps) > steps_before and fix.filtered
                    self.row_steps.append(len(self.steps) - 1 if recorded else None)
                yield self._row(fix)

    def _on_step(
        self,
        dt_s: float,
        z: FloatArray,
        r: FloatArray,
        report: StepReport | TrackerStep,
        fresh: bool,
    ) -> None:
        c = self.fix_filter.counters
        resets = c.quality_resets + c.streak_resets + c.reanchors
        restart = fresh or report.reinitialised or resets != self._resets
        self._resets = resets
        forward = report if isinstance(report, TrackerStep) else None
        if forward is not None and forward.error_reset:
            restart = True
        step = FilterStep(
            dt_s, z.copy(), r.copy(), report.accepted, restart, self.fix_filter.frame, forward
        )
        self.steps.append(step)

    def _row(self, fix: SmoothedFix) -> ReplayRow:
        raw, out = fix.raw, fix.epoch
        unc = fix.uncertainty
        alt: float | None
        if fix.filtered:
            vertical = unc is not None and unc.sigma_u_m is not None
            alt = (
                (out.alt_hae_m if out.alt_hae_m is not None else out.alt_msl_m)
                if vertical
                else None
            )
        else:
            alt = _height_m(raw) if raw.has_position else None
        truth = None
        if self.truth is not None and raw.time_s is not None:
            truth = self.truth(raw.time_s)
        has_position = raw.has_position
        return ReplayRow(
            time_s=raw.time_s,
            mode=int(raw.mode),
            filtered=fix.filtered,
            gated=bool(fix.report is not None and fix.report.gated),
            raw_lat_deg=raw.lat_deg if has_position else None,
            raw_lon_deg=raw.lon_deg if has_position else None,
            raw_alt_m=_height_m(raw) if has_position else None,
            lat_deg=out.lat_deg if has_position else None,
            lon_deg=out.lon_deg if has_position else None,
            alt_m=alt,
            sigma_e_m=None if unc is None else unc.sigma_e_m,
            sigma_n_m=None if unc is None else unc.sigma_n_m,
            sigma_u_m=None if unc is None else unc.sigma_u_m,
            true_lat_deg=None if truth is None else truth[0],
            true_lon_deg=None if truth is None else truth[1],
            true_alt_m=None if truth is None else truth[2],
        )
