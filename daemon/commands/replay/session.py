"""``replay``'s rows: a recorded session through the daemon's decoder and filter.

:class:`SessionReplay` runs a source (a replayed file, the simulator, or any device URI)
through the tracking layer's :class:`~markovgps.daemon.tracking.stream.FixStream` with the
daemon's own :class:`~markovgps.daemon.tracking.fix_filter.FixFilter` (built by
:func:`~markovgps.daemon.tracking.build.filter_from_config`), as fast as the source delivers,
so a replay gives exactly the fixes the daemon would serve. Each epoch becomes one
:class:`ReplayRow`: the receiver's fix, the filter's fix and 1-sigma figures, and the true
position when the source knows it (sim).

With ``record_steps`` every Kalman step (a
:class:`~markovgps.daemon.tracking.fix.FilterStep`: dt, the measurement vector z, its
variances R, the frame z is in, the tracker's forward pass), as the filter fed them to its
engine (the filter's ``on_step`` hook), is kept in a :class:`~.steplog.StepLog` (columns, not
objects) for the fixed-interval smoother (:mod:`.smoother`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

from markovgps.daemon.commands.replay.steplog import StepLog
from markovgps.daemon.tracking.fix import SmoothedFix
from markovgps.daemon.tracking.fix_filter import FixFilter
from markovgps.daemon.tracking.stream import FixStream
from markovgps.drivers.decoder import DecoderCounters
from markovgps.drivers.sources.base import ByteSource, EpochSource

Truth = Callable[[float], tuple[float, float, float] | None]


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


class SessionReplay:
    """A source through the daemon's decoder and filter (a :class:`FixStream`); see the module
    docstring.

    ``max_epochs`` stops after that many epochs (None: at the end of the source, or at
    Ctrl-C for a live one); ``keep`` is the stream's time window. Call :meth:`open` (raises
    DeviceError), then iterate :meth:`rows` once; the source is closed when the rows end.
    """

    def __init__(
        self,
        source: ByteSource | EpochSource,
        fix_filter: FixFilter,
        *,
        max_epochs: int | None = None,
        record_steps: bool = False,
        keep: Callable[[float | None], bool] | None = None,
        gps_week: int | None = None,
    ) -> None:
        self.fix_filter = fix_filter
        self.max_epochs = max_epochs
        self.stream = FixStream(
            source, fix_filter, keep=keep, on_fix=self._on_fix, gps_week=gps_week
        )
        self.steps = StepLog()
        #: With ``record_steps``, per row the index in :attr:`steps` of the step that
        #: produced its fix (None when no step did).
        self.row_steps: list[int | None] = []
        self._record = record_steps
        self._steps_seen = 0
        self.truth: Truth = source.truth
        if record_steps:
            fix_filter.on_step = self.steps.append

    @property
    def decoder_counters(self) -> DecoderCounters:
        return self.stream.decoder_counters

    @property
    def epochs(self) -> int:
        """Epochs replayed so far."""
        return self.stream.counters.epochs

    @property
    def interrupted(self) -> bool:
        """True when Ctrl-C ended the replay."""
        return self.stream.interrupted

    def open(self) -> None:
        """Open the source (DeviceError when it cannot be) and set the decoder's date."""
        self.stream.open()

    def rows(self) -> Iterator[ReplayRow]:
        """One row per epoch, in stream order, until the source ends or ``max_epochs``."""
        for output in self.stream.run(max_epochs=self.max_epochs):
            if isinstance(output, SmoothedFix):
                yield self._row(output)

    def _on_fix(self, fix: SmoothedFix) -> None:
        if self._record:
            recorded = len(self.steps) > self._steps_seen and fix.filtered
            self.row_steps.append(len(self.steps) - 1 if recorded else None)
            self._steps_seen = len(self.steps)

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
            alt = raw.height_m if raw.has_position else None
        truth = None if raw.time_s is None else self.truth(raw.time_s)
        has_position = raw.has_position
        return ReplayRow(
            time_s=raw.time_s,
            mode=int(raw.mode),
            filtered=fix.filtered,
            gated=bool(fix.report is not None and fix.report.gated),
            raw_lat_deg=raw.lat_deg if has_position else None,
            raw_lon_deg=raw.lon_deg if has_position else None,
            raw_alt_m=raw.height_m if has_position else None,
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
