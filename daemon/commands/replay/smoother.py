"""Fixed-interval (RTS) smoothing of a replayed session, over the filter's own steps.

The online filter's steps (:class:`~markovgps.daemon.tracking.fix.FilterStep`: dt, z, R
and the frame, exactly as the daemon's FixFilter fed its bank) are cut into segments at
every restart of the filter (first fix, outage, RTK hand-over, gate streak, fix-quality
change). Per segment the data-independent gains are computed once
(:func:`markovgps.core.kalman.gain_schedule`, any dt, absent rows exact), the forward pass
is :func:`~markovgps.core.kalman.run_schedule` and the backward pass
:func:`markovgps.core.smoother.smooth`. Epochs the gate rejected are absent rows here too,
so the forward pass is the online filter's (up to its steady-state shortcut).

The model is the one the caller gives: for a self-calibrating filter, the error model it
has learned by the end of the session (the online filter ran on earlier guesses, so then
the forward pass is not the online filter's).

Each segment is smoothed in the frame of its first step; z measured in another frame (the
filter re-anchors after 10 km) is moved into it through geodetic coordinates (velocity
rows as they are: the frames' rotation is neglected, as the filter does). The smoothed ENU
positions go back to geodetic with that frame.

Memory: the axes are independent (the bank and the tracker are block diagonal), so they
are smoothed one at a time, and the stored schedule and smoother gains are per axis: n x n
matrices (n = 4 or 5), not the full N x N. The steps come as a
:class:`~.steplog.StepLog` (float64 columns, not per-step objects); the tracker's forward
pass is read from it one axis's columns at a time.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from markovgps.core.design import BankDesign
from markovgps.core.frames import LocalFrame
from markovgps.core.kalman import gain_schedule, run_schedule
from markovgps.core.smoother import rts, smooth, smoother_gains
from markovgps.core.tracker import TrackerDesign, axis_blocks, axis_columns
from markovgps.daemon.commands.replay.session import ReplayRow
from markovgps.daemon.commands.replay.steplog import (
    ACCEPTED,
    DT,
    FRAME,
    PACKED,
    RESTART,
    R,
    StepLog,
    Z,
)  # fmt: skip
from markovgps.daemon.tracking.fix import FilterStep

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, slots=True, eq=False)
class SmoothedSteps:
    """Per step (S,): smoothed and forward-filtered geodetic positions (S, 3) as
    (lat_deg, lon_deg, alt_m), and the smoothed 1-sigma (S, 3) east/north/up in metres.
    Rows of steps outside any usable segment are NaN."""

    smoothed: FloatArray
    forward: FloatArray
    sigma_m: FloatArray


def segments(steps: Sequence[FilterStep]) -> list[range]:
    """Index ranges of ``steps`` between the filter's restarts."""
    log = _log(steps)
    if not log:
        return []
    starts = sorted({0, *(int(k) for k in np.flatnonzero(log.flag(range(len(log)), RESTART)))})
    ends = [*starts[1:], len(log)]
    return [range(a, b) for a, b in zip(starts, ends, strict=True) if b > a]


def _log(steps: Sequence[FilterStep]) -> StepLog:
    """``steps`` as a :class:`StepLog` (itself when it is one)."""
    return steps if isinstance(steps, StepLog) else StepLog(steps)


def _measurements(log: StepLog, rows: range, frame: LocalFrame) -> FloatArray:
    """z (T, 6) of steps ``rows`` in ``frame``; gated steps are all absent."""
    z = log.numbers(rows, Z)
    accepted = log.flag(rows, ACCEPTED)
    frames = log.ints(rows, FRAME)
    for k in range(len(rows)):
        step_frame = log.frame_of(int(frames[k]))
        if not accepted[k]:
            z[k] = math.nan
        elif step_frame is not None and step_frame is not frame and not np.isnan(z[k, 0]):
            up = z[k, 4]
            lat, lon, alt = step_frame.to_geodetic(z[k, 0], z[k, 2], 0.0 if np.isnan(up) else up)
            e, n, u = frame.to_enu(lat, lon, alt)
            z[k, 0], z[k, 2], z[k, 4] = float(e), float(n), math.nan if np.isnan(up) else float(u)
    return z


def _smooth_axis(
    axis: BankDesign, dt_s: FloatArray, z: FloatArray, r: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """One axis over one segment: smoothed and forward position (T,) and smoothed position
    variance (T,), from its 1-axis bank (``z``, ``r`` (T, 2): that axis's rows)."""
    schedule = gain_schedule(axis, dt_s, r, ~np.isnan(z))
    x_pred, x_filt = run_schedule(schedule, z)
    gains = smoother_gains(schedule)
    del schedule  # the forward covariances are in the gains now: free them first
    x_smooth = smooth(gains, x_pred, x_filt)
    return x_smooth[:, 0], x_filt[:, 0], gains.P_smooth[:, 0, 0]


def smooth_steps(design: BankDesign | TrackerDesign, steps: Sequence[FilterStep]) -> SmoothedSteps:
    """The RTS smoother over every segment of ``steps`` (see the module docstring; a
    :class:`StepLog` is read in place, any other sequence copied into one).

    The bank is block diagonal over its axes (MODEL.md section 5), so each axis is smoothed
    on its own, one after the other: the stored schedule is n x n per epoch for one axis at a
    time, not the bank's N x N.
    """
    log = _log(steps)
    S = len(log)
    out = np.full((S, 3), math.nan)
    fwd = np.full((S, 3), math.nan)
    sig = np.full((S, 3), math.nan)
    axes = (
        [BankDesign((axis,), design.velocity) for axis in design.axes]
        if isinstance(design, BankDesign)
        else []
    )
    for seg in segments(log):
        frame = log.frame_of(int(log.ints(range(seg.start, seg.start + 1), FRAME)[0]))
        if frame is None:
            continue
        if log.has_forward:
            step_var = design.step_var_m2 if isinstance(design, TrackerDesign) else np.zeros(3)
            _smooth_forward(log, seg, frame, out[seg.start : seg.stop], fwd[seg.start : seg.stop],
                            sig[seg.start : seg.stop], step_var)  # fmt: skip
            continue
        assert isinstance(design, BankDesign), "a tracker's steps carry their forward pass"
        z = _measurements(log, seg, frame)
        dt_s = log.numbers(seg, DT)
        r = log.numbers(seg, R)
        smoothed = np.empty((len(seg), 3))
        forward = np.empty((len(seg), 3))
        var = np.empty((len(seg), 3))
        for a, axis in enumerate(axes):
            rows = slice(2 * a, 2 * a + 2)
            smoothed[:, a], forward[:, a], var[:, a] = _smooth_axis(
                axis, dt_s, z[:, rows], r[:, rows]
            )
        for target, x in ((out, smoothed), (fwd, forward)):
            lat, lon, alt = frame.to_geodetic(x[:, 0], x[:, 1], x[:, 2])
            target[seg.start : seg.stop] = np.column_stack((lat, lon, alt))
        sig[seg.start : seg.stop] = np.sqrt(np.maximum(var, 0.0))
    return SmoothedSteps(out, fwd, sig)


def _smooth_forward(
    log: StepLog,
    seg: range,
    frame: LocalFrame,
    out: FloatArray,
    fwd: FloatArray,
    sig: FloatArray,
    step_var_m2: FloatArray,
) -> None:
    """RTS over the robust tracker's recorded forward pass (core/tracker.py) of steps
    ``seg``: its down-weighted and rejected rows are in that pass, so the smoother sees what
    the filter saw. ``out``/``fwd``/``sig`` (len(seg), 3) are filled; the sigmas include
    the error steps' variance ``step_var_m2`` (3,) as the served ones do
    (``Tracker.reported_position_var_m2``).

    One axis at a time, from the log's columns: the per-epoch memory is one axis's blocks
    (Phi, P(k|k-1), P(k|k), Ps: four n x n, three states of n) beside the log itself."""
    sizes = log.sizes
    assert sizes is not None
    pos_s, pos_f, var_s = (np.empty((len(seg), 3)) for _ in range(3))
    offset = 0
    for a in range(3):  # the state is block-diagonal per axis: one small RTS per axis
        cols = axis_columns(sizes, a)
        packed = log.numbers(seg, slice(PACKED + cols.start, PACKED + cols.stop))
        x_pred, x_filt, P_pred, P_filt = axis_blocks(packed, sizes[a])
        del packed  # x_pred and x_filt are views of it
        phi = log.phi_blocks(seg, offset, sizes[a])
        xs, Ps = rts(phi, x_pred, P_pred, x_filt, P_filt)
        pos_s[:, a], pos_f[:, a], var_s[:, a] = xs[:, 0], x_filt[:, 0], Ps[:, 0, 0]
        del phi, x_pred, x_filt, P_pred, P_filt, xs, Ps
        offset += sizes[a]
    # the served sigma's floor (Tracker.reported_position_var_m2) holds for the smoothed
    # one too, at the level of the end of each run of floored steps: a smoothed estimate
    # over a still stretch is a time average over the whole stretch
    floor = log.numbers(seg, slice(-3, None))
    for k in range(len(seg) - 2, -1, -1):
        run = (floor[k] > 0.0) & (floor[k + 1] > 0.0)
        floor[k, run] = floor[k + 1, run]
    var_s = np.maximum(var_s, floor) + step_var_m2
    for target, x in ((out, pos_s), (fwd, pos_f)):
        lat, lon, alt = frame.to_geodetic(x[:, 0], x[:, 1], x[:, 2])
        target[:] = np.column_stack((lat, lon, alt))
    sig[:] = np.sqrt(np.maximum(var_s, 0.0))


def smooth_rows(
    design: BankDesign | TrackerDesign,
    rows: Sequence[ReplayRow],
    row_steps: Sequence[int | None],
    steps: Sequence[FilterStep],
) -> Iterator[ReplayRow]:
    """``rows`` with their ``smooth_*`` members from :func:`smooth_steps` (filtered rows
    only; the height and its sigma only where the filtered fix has a height), one at a time:
    the smoothed rows are not held all at once beside ``rows``."""
    if not steps:
        yield from rows
        return
    result = smooth_steps(design, steps)
    for row, k in zip(rows, row_steps, strict=True):
        if k is None or not row.filtered or math.isnan(result.smoothed[k, 0]):
            yield row
            continue
        lat, lon, alt = (float(v) for v in result.smoothed[k])
        se, sn, su = (float(v) for v in result.sigma_m[k])
        vertical = row.alt_m is not None
        yield dataclasses.replace(
            row,
            smooth_lat_deg=lat,
            smooth_lon_deg=lon,
            smooth_alt_m=alt if vertical else None,
            smooth_sigma_e_m=se,
            smooth_sigma_n_m=sn,
            smooth_sigma_u_m=su if vertical else None,
        )
