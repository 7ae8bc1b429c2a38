"""The one walk of a source through the decoder and, optionally, the filter.

:class:`FixStream` is source -> :class:`~markovgps.drivers.decoder.StreamDecoder` ->
(:class:`~markovgps.daemon.tracking.fix_filter.FixFilter`) -> outputs. The daemon's pipeline,
``replay`` and ``evaluate`` run it with a filter; ``calibrate`` and ``decode`` without one.
It can be driven two ways:

* **pushed** (the daemon's event loop reads the device): :meth:`FixStream.process` takes one
  item the source gave (a :class:`~markovgps.drivers.sources.base.Chunk` of bytes, or an
  epoch from an epoch source) and returns what it completes; :meth:`FixStream.flush` the
  rest at the end of the stream (or when the line went quiet).
* **pulled** (the offline commands): :meth:`FixStream.run` reads the source until it ends,
  ``max_epochs`` or Ctrl-C, yields every output and closes the source.

Outputs, in stream order: a :class:`~markovgps.daemon.tracking.fix.SmoothedFix` per epoch
(``filtered`` False and the receiver's own fix without a filter), and the decoder's other
reports as they are (:class:`~markovgps.drivers.sky.Sky`, DCOL records, link events).

Hooks: ``on_frame`` sees every frame as received (the daemon passes NMEA on to its
clients); ``on_fix`` every fix as soon as the filter made it; ``keep`` decides per epoch
time whether an epoch takes part (a ``--start/--end`` window: epochs outside it are counted
and dropped before the filter); the filter's own ``on_step`` hook sees its Kalman steps.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

from markovgps.core.errors import EndOfSourceError
from markovgps.daemon.tracking.fix import SmoothedFix
from markovgps.daemon.tracking.fix_filter import FixFilter
from markovgps.drivers.decoder import DecoderCounters, Report, StreamDecoder
from markovgps.drivers.epoch import Epoch
from markovgps.drivers.framing import Frame
from markovgps.drivers.sources.base import ByteSource, Chunk, EpochSource

log = logging.getLogger(__name__)

#: What a stream gives: one smoothed (or passed-on) fix per epoch, and the other reports.
StreamOutput = SmoothedFix | Report

#: How long one :meth:`FixStream.run` read waits for the source, s.
READ_TIMEOUT_S = 0.25


@dataclass(slots=True)
class StreamCounters:
    """What went through the stream (cumulative)."""

    chunks: int = 0
    epochs: int = 0
    outside_window: int = 0


class FixStream:
    """A source through the decoder and (when ``fix_filter`` is given) the filter.

    Construct, :meth:`open` (raises DeviceError), then either push items with
    :meth:`process` or pull everything with :meth:`run`.
    """

    def __init__(
        self,
        source: ByteSource | EpochSource,
        fix_filter: FixFilter | None = None,
        *,
        keep: Callable[[float | None], bool] | None = None,
        on_frame: Callable[[Frame], None] | None = None,
        on_fix: Callable[[SmoothedFix], None] | None = None,
        gps_week: int | None = None,
    ) -> None:
        """``gps_week``: the configured GPS week of measurements without one
        (``[device] gps_week``; see :class:`StreamDecoder`)."""
        self.source = source
        self.fix_filter = fix_filter
        self.keep = keep
        self.on_fix = on_fix
        self.decoder = StreamDecoder(source.path, gps_week=gps_week)
        self.decoder.on_frame = on_frame
        self.counters = StreamCounters()
        self.interrupted = False  # run() stopped by Ctrl-C
        self._remaining: int | None = None  # epochs run() may still give

    @property
    def path(self) -> str:
        """The source's device path."""
        return self.source.path

    @property
    def decoder_counters(self) -> DecoderCounters:
        """The decoder's counters (frames, checksums, discarded bytes)."""
        return self.decoder.counters

    def open(self) -> None:
        """Open the source and give the decoder the day it says the session is from."""
        self.source.open()
        self.apply_date_hint()

    def apply_date_hint(self) -> None:
        """Give the decoder the day the opened source says the session is from (a replayed
        gpsd log's ``# Date:``), if it says one."""
        hint = self.source.date_hint
        if hint is not None:
            self.decoder.set_date_hint(hint)

    # -- pushed ----------------------------------------------------------------------------
    def process(self, item: Chunk | Epoch) -> list[StreamOutput]:
        """The outputs one item of the source completes (often none, for a chunk)."""
        if isinstance(item, Chunk):
            self.counters.chunks += 1
            return self._outputs(self.decoder.feed(item.data, item.rx_time_s))
        return self._outputs([item])

    def flush(self, *, end_of_stream: bool = True) -> list[StreamOutput]:
        """What the decoder still holds (see :meth:`StreamDecoder.flush`)."""
        return self._outputs(self.decoder.flush(end_of_stream=end_of_stream))

    def _outputs(self, reports: list[Report]) -> list[StreamOutput]:
        out: list[StreamOutput] = []
        for report in reports:
            if not isinstance(report, Epoch):
                out.append(report)
                continue
            if self.keep is not None and not self.keep(report.time_s):
                self.counters.outside_window += 1
                continue
            if self._remaining is not None:
                if self._remaining <= 0:
                    continue
                self._remaining -= 1
            self.counters.epochs += 1
            fix_filter = self.fix_filter
            fix = (
                SmoothedFix.unfiltered(report) if fix_filter is None else fix_filter.process(report)
            )
            if self.on_fix is not None:
                self.on_fix(fix)
            out.append(fix)
        return out

    # -- pulled ----------------------------------------------------------------------------
    def run(
        self, *, max_epochs: int | None = None, duration_s: float | None = None
    ) -> Iterator[StreamOutput]:
        """Every output until the source ends, ``max_epochs`` epochs were given,
        ``duration_s`` seconds passed, or Ctrl-C (:attr:`interrupted`); the source is closed
        when the outputs end. Epochs past ``max_epochs`` do not reach the filter."""
        self._remaining = max_epochs
        end_s = None if duration_s is None else time.monotonic() + duration_s
        try:
            while self._remaining is None or self._remaining > 0:
                if end_s is not None and time.monotonic() >= end_s:
                    break
                try:
                    item = self.source.read(READ_TIMEOUT_S)
                except EndOfSourceError:
                    break
                except KeyboardInterrupt:
                    log.info("%s: stopped by Ctrl-C", self.source.path)
                    self.interrupted = True
                    break
                if item is not None:
                    yield from self.process(item)
            yield from self.flush()
        finally:
            self._remaining = None
            self.source.close()
