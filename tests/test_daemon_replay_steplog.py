"""``replay --smooth`` over the robust tracker (the default filter): the steps are held as
columns (daemon/commands/replay/steplog.py), exactly, and smoothed per axis from them."""

from __future__ import annotations

import math
import tracemalloc
from collections.abc import Iterator

import numpy as np
import pytest

from markovgps.core.frames import LocalFrame
from markovgps.core.smoother import rts
from markovgps.core.tracker import Tracker, TrackerForward, axis_columns
from markovgps.daemon.commands.replay import steplog
from markovgps.daemon.commands.replay.smoother import segments, smooth_steps
from markovgps.daemon.commands.replay.steplog import PACKED, StepLog
from markovgps.daemon.config import DEFAULTS
from markovgps.daemon.tracking.build import filter_from_config
from markovgps.daemon.tracking.fix import FilterStep

FRAME = LocalFrame(45.0, 7.0, 300.0)
R = np.array([1.0, 0.01, 1.0, 0.01, 4.0, 0.04])


def _tracker_steps(count: int, seed: int) -> tuple[Tracker, list[FilterStep]]:
    """``count`` steps of the default tracker over a seeded random walk at 1 Hz (every 700th
    an outage of 100 s: a restart), as the FixFilter hands them to ``on_step``."""
    tracker = filter_from_config(DEFAULTS).bank
    assert isinstance(tracker, Tracker)
    return tracker, list(_steps(tracker, count, seed))


def _steps(tracker: Tracker, count: int, seed: int) -> Iterator[FilterStep]:
    rng = np.random.default_rng(seed)
    walk = np.cumsum(rng.normal(0.0, 0.5, (count, 3)), axis=0) + rng.normal(0.0, 1.0, (count, 3))
    for k, (e, n, u) in enumerate(walk):
        dt = 100.0 if k and k % 700 == 0 else 1.0
        z = np.array([e, math.nan, n, math.nan, u, math.nan])
        step = tracker.step(dt, z, R)
        fwd = TrackerForward.of(step, tracker.design.n_per_axis, tracker.position_var_floor_m2)
        restart = step.reinitialised or step.error_reset  # as FixFilter._step marks it
        yield FilterStep(dt, z, R, step.accepted, restart, FRAME, fwd)


def test_the_log_gives_back_every_step_exactly(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(steplog, "CHUNK_STEPS", 64)  # several blocks, and a partial last one
    _, steps = _tracker_steps(300, seed=3)
    log = StepLog(steps)
    assert len(log) == 300 and log.has_forward
    for step, back in zip(steps, log, strict=True):
        assert (back.dt_s, back.accepted, back.restart, back.frame) == (
            step.dt_s, step.accepted, step.restart, step.frame,
        )  # fmt: skip
        np.testing.assert_array_equal(back.z, step.z)
        np.testing.assert_array_equal(back.r, step.r)
        assert step.forward is not None and back.forward is not None
        assert back.forward.phi is step.forward.phi  # the cached transition, not a copy
        np.testing.assert_array_equal(back.forward.packed, step.forward.packed)
        assert back.forward.sizes == step.forward.sizes
        assert (back.forward.error_reset, back.forward.reinitialised) == (
            step.forward.error_reset, step.forward.reinitialised,
        )  # fmt: skip
    assert [s.restart for s in log[290:]] == [s.restart for s in steps[290:]]


def _per_step_reference(steps: list[FilterStep], seg: range) -> tuple[np.ndarray, np.ndarray]:
    """The smoother as it was before the log (per step objects, TrackerForward.axis lists):
    smoothed ENU position (T, 3) and its variance (T, 3), before the served floor."""
    forward = [s.forward for s in steps[seg.start : seg.stop]]
    pos, var = np.empty((len(seg), 3)), np.empty((len(seg), 3))
    for a in range(3):
        blocks = [f.axis(a) for f in forward if f is not None]
        phi, x_pred, x_filt, P_pred, P_filt = (np.array(m) for m in zip(*blocks, strict=True))
        xs, Ps = rts(phi, x_pred, P_pred, x_filt, P_filt)
        pos[:, a], var[:, a] = xs[:, 0], Ps[:, 0, 0]
    return pos, var


def test_smoothing_from_the_log_is_the_per_step_smoother() -> None:
    """Nothing is rounded on the way into the log and the operations are the same, so the
    smoothed positions and sigmas agree with the per-step computation to the rounding of
    the geodetic conversion (1e-12 relative: a few ulps)."""
    tracker, steps = _tracker_steps(2000, seed=4)
    result = smooth_steps(tracker.design, StepLog(steps))
    segs = segments(steps)
    assert len(segs) == 3  # the two outages restart the filter
    for seg in segs:
        pos, var = _per_step_reference(steps, seg)
        lat, lon, alt = FRAME.to_geodetic(pos[:, 0], pos[:, 1], pos[:, 2])
        np.testing.assert_allclose(
            result.smoothed[seg.start : seg.stop], np.column_stack((lat, lon, alt)), rtol=1e-12
        )
        floor = np.array([s.forward.floor_var_m2 for s in steps[seg.start : seg.stop]])  # type: ignore[union-attr]
        unfloored = floor.max(axis=1) == 0.0
        np.testing.assert_allclose(
            result.sigma_m[seg.start : seg.stop][unfloored],
            np.sqrt(var[unfloored] + tracker.design.step_var_m2),  # + the steps
            rtol=1e-12,
        )
        assert np.all(result.sigma_m[seg.start : seg.stop] ** 2 >= floor * (1 - 1e-12))


def test_the_tracker_path_holds_and_smooths_per_axis_bytes_per_epoch(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Per epoch the log holds the step's numbers once, in float64 (dt, z, r, the packed
    per-axis blocks: 13 + L values) and three int32; smoothing adds, one axis of n states at
    a time, its packed columns (2 n + n (n + 1)), Phi, P(k|k-1), P(k|k) and Ps (four n x n)
    and xs (n), plus the (T, 3) results: not the tracker's N x N matrices (N = 3 n)."""
    monkeypatch.setattr(steplog, "CHUNK_STEPS", 1024)
    count = 4 * steplog.CHUNK_STEPS  # whole blocks: what is allocated is what is used
    tracker = filter_from_config(DEFAULTS).bank
    assert isinstance(tracker, Tracker)
    sizes = tracker.design.n_per_axis
    width = sum(axis_columns(sizes, a).stop - axis_columns(sizes, a).start for a in range(3)) + 3
    steps = list(_steps(tracker, count, seed=5))
    tracemalloc.start()
    try:
        log = StepLog(steps)
        held, _ = tracemalloc.get_traced_memory()
        tracemalloc.reset_peak()
        result = smooth_steps(tracker.design, log)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert np.isfinite(result.smoothed).all()
    assert log.numbers(range(0, 1), slice(PACKED, None)).shape[1] == width
    stored = 8 * (13 + width) + 3 * 4
    n = max(sizes)
    smoothing = 8 * ((2 * n + n * (n + 1)) + 4 * n * n + n + 3 * 3 * 3)
    assert held / count < 1.1 * stored
    assert (peak - held) / count < 1.5 * smoothing < 8 * 4 * (3 * n) ** 2
