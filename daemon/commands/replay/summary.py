"""The summary of a replayed session: counts, gaps, and how far the filter moved the fixes.

:class:`SessionSummary` is fed the rows one at a time (constant memory but for one float
per epoch, the time tags' spacing). Distances are in a local east/north/up frame at the
first fix. Reported:

* ``epochs``, ``fixes`` (epochs with a position), ``filtered``, ``gated``;
* ``gaps``: intervals between consecutive time tags longer than 1.5 times the median
  interval, the epochs they miss and the longest;
* the spread: RMS horizontal and vertical distance between the filtered and the raw fix,
  and the per-axis standard deviation (east/north/up) of the raw, filtered and smoothed
  fixes about their means, over the filtered epochs;
* with a simulator's truth: the RMS horizontal and vertical error of each.
"""

from __future__ import annotations

import math
from array import array
from collections.abc import Iterable, Iterator

import numpy as np
from numpy.typing import NDArray

from markovgps.core.frames import LocalFrame
from markovgps.daemon.commands.replay.session import ReplayRow

GAP_FACTOR = 1.5
BLOCK_ROWS = 1024  # rows converted to ENU at once
KINDS = ("raw", "filtered", "smoothed")

FloatArray = NDArray[np.float64]


class _Moments:
    """Running count, mean and sum of squared deviations per column; NaN values skipped.

    Blocks are merged with Chan et al.'s pairwise update.
    """

    def __init__(self, columns: int) -> None:
        self.n = np.zeros(columns)
        self.mean = np.zeros(columns)
        self.m2 = np.zeros(columns)

    def add_block(self, values: FloatArray) -> None:
        """``values`` (rows, columns)."""
        ok = ~np.isnan(values)
        n_b = ok.sum(axis=0).astype(np.float64)
        if not n_b.any():
            return
        safe = np.where(ok, values, 0.0)
        mean_b = np.divide(safe.sum(axis=0), n_b, out=np.zeros_like(n_b), where=n_b > 0)
        m2_b = np.where(ok, (values - mean_b) ** 2, 0.0).sum(axis=0)
        n = self.n + n_b
        delta = mean_b - self.mean
        w = np.divide(n_b, n, out=np.zeros_like(n), where=n > 0)
        self.mean = self.mean + delta * w
        self.m2 = self.m2 + m2_b + delta**2 * self.n * w
        self.n = n

    def std(self) -> list[float]:
        return [math.sqrt(m / n) if n else math.nan for m, n in zip(self.m2, self.n, strict=True)]


def _rms_hv(d: FloatArray) -> FloatArray:
    """(rows, 2): horizontal and vertical squared distances of ENU differences (rows, 3)."""
    return np.column_stack((d[:, 0] ** 2 + d[:, 1] ** 2, d[:, 2] ** 2))


def _rms(m: _Moments) -> list[float]:
    """The root of the mean of the accumulated squares."""
    return [math.sqrt(float(v)) if n else math.nan for v, n in zip(m.mean, m.n, strict=True)]


def _fmt(values: Iterable[float]) -> str:
    return " ".join("-" if math.isnan(v) else f"{v:.3f}" for v in values)


class SessionSummary:
    """Accumulates the rows of one replay (see the module docstring)."""

    def __init__(self) -> None:
        self.epochs = 0
        self.fixes = 0
        self.filtered = 0
        self.gated = 0
        self.smoothed = False
        self.has_truth = False
        self._frame: LocalFrame | None = None
        self._intervals = array("d")
        self._last_time_s: float | None = None
        self._block: list[tuple[float | None, ...]] = []
        self._spread = {kind: _Moments(3) for kind in KINDS}
        self._moved = _Moments(2)
        self._errors = {kind: _Moments(2) for kind in KINDS}

    def observe(self, rows: Iterable[ReplayRow]) -> Iterator[ReplayRow]:
        """Pass ``rows`` through, adding each to the summary."""
        for row in rows:
            self.add(row)
            yield row
        self.finish()

    def add(self, row: ReplayRow) -> None:
        """Count one row (positions are converted and accumulated by the block)."""
        self.epochs += 1
        if row.time_s is not None:
            if self._last_time_s is not None and row.time_s > self._last_time_s:
                self._intervals.append(row.time_s - self._last_time_s)
            self._last_time_s = row.time_s
        if row.raw_lat_deg is not None:
            self.fixes += 1
        if not row.filtered:
            return
        self.filtered += 1
        self.gated += row.gated
        self.smoothed |= row.smooth_lat_deg is not None
        self.has_truth |= row.true_lat_deg is not None
        self._block.append(
            (
                row.raw_lat_deg, row.raw_lon_deg, row.raw_alt_m,
                row.lat_deg, row.lon_deg, row.alt_m,
                row.smooth_lat_deg, row.smooth_lon_deg, row.smooth_alt_m,
                row.true_lat_deg, row.true_lon_deg, row.true_alt_m,
            )
        )  # fmt: skip
        if len(self._block) >= BLOCK_ROWS:
            self.finish()

    def finish(self) -> None:
        """Accumulate the pending block (called by :meth:`observe` at the end)."""
        if not self._block:
            return
        geo = np.array(self._block, dtype=np.float64)  # None -> NaN
        self._block.clear()
        if self._frame is None:
            lat, lon, alt = geo[0, 0], geo[0, 1], geo[0, 2]
            self._frame = LocalFrame(float(lat), float(lon), 0.0 if np.isnan(alt) else float(alt))
        enu = {}
        for i, kind in enumerate((*KINDS, "true")):
            lat, lon, alt = geo[:, 3 * i], geo[:, 3 * i + 1], geo[:, 3 * i + 2]
            e, n, u = self._frame.to_enu(lat, lon, np.nan_to_num(alt))
            enu[kind] = np.column_stack((e, n, np.where(np.isnan(alt), np.nan, u)))
        self._moved.add_block(_rms_hv(enu["filtered"] - enu["raw"]))
        for kind in KINDS:
            self._spread[kind].add_block(enu[kind])
            self._errors[kind].add_block(_rms_hv(enu[kind] - enu["true"]))

    def gaps(self) -> tuple[int, int, float]:
        """(gaps, epochs missed in them, longest interval s) against the median interval."""
        if not self._intervals:
            return 0, 0, math.nan
        dt = np.frombuffer(self._intervals, dtype=np.float64)
        nominal = float(np.median(dt))
        long = dt[dt > GAP_FACTOR * nominal]
        missed = int(np.sum(np.round(long / nominal) - 1.0)) if nominal > 0.0 else 0
        return int(long.size), missed, float(dt.max())

    def spread_std_m(self, kind: str) -> list[float]:
        """Standard deviation (east, north, up) of ``kind``'s fixes about their mean, m."""
        return self._spread[kind].std()

    def moved_rms_m(self) -> list[float]:
        """RMS (horizontal, vertical) distance between filtered and raw fixes, m."""
        return _rms(self._moved)

    def error_rms_m(self, kind: str) -> list[float]:
        """RMS (horizontal, vertical) error of ``kind``'s fixes against the truth, m."""
        return _rms(self._errors[kind])

    def lines(self) -> list[str]:
        """The summary as ``name: value`` lines."""
        gaps, missed, longest = self.gaps()
        kinds = KINDS if self.smoothed else KINDS[:2]
        out = [
            f"epochs: {self.epochs}",
            f"fixes: {self.fixes}",
            f"filtered: {self.filtered}",
            f"gated: {self.gated}",
            f"gaps: {gaps} (missing epochs {missed}, longest interval "
            f"{'-' if math.isnan(longest) else f'{longest:g}'} s)",
            f"filtered_vs_raw_rms_m (horizontal vertical): {_fmt(self.moved_rms_m())}",
        ]
        out += [f"{k}_std_m (east north up): {_fmt(self.spread_std_m(k))}" for k in kinds]
        if self.has_truth:
            out += [
                f"{k}_error_rms_m (horizontal vertical): {_fmt(self.error_rms_m(k))}" for k in kinds
            ]
        return out
