"""A replayed session scored against its truth: raw, filtered, smoothed and the baseline.

:func:`evaluate_rows` takes the replay's rows (:class:`~markovgps.daemon.commands.replay.
session.ReplayRow`: the receiver's fix, the served fix and its sigmas, the RTS-smoothed fix
and its sigmas) and a :class:`~markovgps.daemon.tracking.truth.Truth` (or the rows' own ``true_*``
from a simulator), matches them by UTC time to the tenth of a second and scores with
:mod:`markovgps.core.evaluation`, in one local east/north/up frame at the first matched true
position. Heights are ellipsoidal (a receiver that gives MSL without a geoid separation is
compared as it is: such a session's vertical figures are off by the geoid height).

* **raw**: the receiver's fix; **filtered**: the fix the daemon serves (the receiver's own
  where it passes a fix through, e.g. RTK; no sigma there, so such epochs are left out of the
  NEES and the coverage); **smoothed**: the RTS-smoothed fix, the served one where there is
  none; **baseline**: the running mean of the raw fixes (what a static antenna can have
  without a model).
* Per fix epoch without a truth: ``unmatched``. The east-north covariance of a fix is not in
  the rows, so the horizontal coverage takes it as 0.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from markovgps.core.evaluation import (
    AXES,
    COVERAGE_PROBABILITIES,
    Score,
    Verdict,
    enu_series,
    never_worse,
    running_mean,
    score,
)
from markovgps.core.frames import LocalFrame
from markovgps.daemon.commands.replay.session import ReplayRow
from markovgps.daemon.tracking.truth import Truth, TruthError

FloatArray = NDArray[np.float64]
SERIES = ("raw", "filtered", "smoothed", "baseline")


@dataclass(frozen=True, slots=True, eq=False)
class MatchedSeries:
    """The matched epochs (T,) in the local frame: ``time_s``, ``truth`` (T, 3) and per
    series name the fix (T, 3) and its 1-sigma (T, 3) or None (metres, NaN where absent)."""

    frame: LocalFrame
    time_s: FloatArray
    truth: FloatArray
    fixes: dict[str, FloatArray]
    sigmas: dict[str, FloatArray | None]
    unmatched: int


@dataclass(frozen=True, slots=True, eq=False)
class Evaluation:
    """The scores per series name (:data:`SERIES`; "smoothed" absent when not smoothed),
    the never-worse verdicts of filtered and smoothed against raw, and what was matched."""

    truth: str
    epochs: int
    scores: dict[str, Score]
    verdicts: dict[str, Verdict]
    series: MatchedSeries

    def ratio(self, name: str, figure: str) -> float:
        """``figure`` (a Score member: a float or an east/north/up triple -> its horizontal
        counterpart is ``rms_h_m``) of ``name`` divided by raw's."""
        a = getattr(self.scores[name], figure)
        b = getattr(self.scores["raw"], figure)
        return float(a) / float(b) if b else math.nan


def _geodetic(rows: Sequence[ReplayRow], prefix: str) -> FloatArray:
    return np.array(
        [
            [
                _nan(getattr(r, f"{prefix}lat_deg")),
                _nan(getattr(r, f"{prefix}lon_deg")),
                _nan(getattr(r, f"{prefix}alt_m")),
            ]
            for r in rows
        ],
        dtype=np.float64,
    ).reshape(-1, 3)


def _sigma(rows: Sequence[ReplayRow], prefix: str) -> FloatArray:
    return np.array(
        [
            [
                _nan(getattr(r, f"{prefix}sigma_e_m")),
                _nan(getattr(r, f"{prefix}sigma_n_m")),
                _nan(getattr(r, f"{prefix}sigma_u_m")),
            ]
            for r in rows
        ],
        dtype=np.float64,
    ).reshape(-1, 3)


def _nan(value: float | None) -> float:
    return math.nan if value is None else float(value)


def raw_positions(rows: Sequence[ReplayRow]) -> FloatArray:
    """(N, 3) lat/lon/height of the rows' raw fixes (NaN rows where there is none)."""
    return _geodetic(rows, "raw_")


def match(rows: Sequence[ReplayRow], truth: Truth | None) -> MatchedSeries:
    """The rows with a raw fix, matched with ``truth`` (None: the rows' own ``true_*``)."""
    fixed = [r for r in rows if r.raw_lat_deg is not None and r.time_s is not None]
    t = np.array([r.time_s for r in fixed], dtype=np.float64)
    true_geo = _geodetic(fixed, "true_") if truth is None else truth.at(t)
    matched = np.isfinite(true_geo[:, 0])
    if not matched.any():
        raise TruthError(
            f"no epoch of the session matches the truth ({len(fixed)} fixes"
            + ("" if truth is None else f"; truth: {truth.description}")
            + ")"
        )
    keep = [r for r, m in zip(fixed, matched, strict=True) if m]
    true_geo = true_geo[matched]
    frame = LocalFrame(*(float(v) for v in true_geo[0]))
    raw = enu_series(frame, *_geodetic(keep, "raw_").T)
    served = enu_series(frame, *_geodetic(keep, "").T)
    served_sigma = _sigma(keep, "")
    smooth_geo = _geodetic(keep, "smooth_")
    fixes = {"raw": raw, "filtered": served, "baseline": running_mean(raw)}
    sigmas: dict[str, FloatArray | None] = {"raw": None, "filtered": served_sigma, "baseline": None}
    if np.isfinite(smooth_geo[:, 0]).any():
        smooth = enu_series(frame, *smooth_geo.T)
        smooth_sigma = _sigma(keep, "smooth_")
        missing = ~np.isfinite(smooth[:, 0])
        smooth[missing] = served[missing]  # not smoothed (passed through): the served fix
        smooth_sigma[missing] = math.nan
        # a 2-D smoothed fix has no height: the served one's (as the served fix has)
        vertical = ~np.isfinite(smooth[:, 2])
        smooth[vertical, 2] = served[vertical, 2]
        fixes["smoothed"] = smooth
        sigmas["smoothed"] = smooth_sigma
    return MatchedSeries(
        frame,
        t[matched],
        enu_series(frame, *true_geo.T),
        fixes,
        sigmas,
        int((~matched).sum()),
    )


def evaluate_rows(rows: Sequence[ReplayRow], truth: Truth | None) -> Evaluation:
    """Score the rows against ``truth`` (see the module docstring); TruthError when no epoch
    matches."""
    m = match(rows, truth)
    scores = {
        name: score(m.time_s, m.truth, fix, m.sigmas[name], unmatched=m.unmatched)
        for name, fix in m.fixes.items()
    }
    verdicts: dict[str, Verdict] = {
        name: never_worse(scores[name], scores["raw"])
        for name in ("filtered", "smoothed")
        if name in scores
    }
    description = "the simulator's truth" if truth is None else truth.description
    return Evaluation(description, len(rows), scores, verdicts, m)


# -- output ---------------------------------------------------------------------------------


def _f(value: float | None, digits: int = 3) -> str:
    return "-" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def text_lines(ev: Evaluation) -> list[str]:
    """The evaluation as ``name: value`` lines and a table (metres)."""
    raw = ev.scores["raw"]
    lines = [
        f"truth: {ev.truth}",
        f"epochs: {ev.epochs}",
        f"matched: {raw.matched}",
        f"unmatched: {raw.unmatched}",
        "",
        f"{'series':<10} {'rms_e':>8} {'rms_n':>8} {'rms_u':>8} {'rms_h':>8} {'h_p50':>8} "
        f"{'h_p95':>8} {'h_p99':>8} {'h_worst':>8}  {'nees e/n/u':>18}  {'in95 e/n/u/h':>23}",
    ]
    for name in SERIES:
        s = ev.scores.get(name)
        if s is None:
            continue
        nees = "-" if s.nees_enu is None else "/".join(_f(v, 2) for v in s.nees_enu)
        cov = "-"
        if s.coverage_enu is not None and s.coverage_h is not None:
            cov = "/".join(_f(v, 3) for v in (*s.coverage_enu[1], s.coverage_h[1]))
        lines.append(
            f"{name:<10} {_f(s.rms_enu_m[0]):>8} {_f(s.rms_enu_m[1]):>8} {_f(s.rms_enu_m[2]):>8} "
            f"{_f(s.rms_h_m):>8} {_f(s.h_p50_m):>8} {_f(s.h_p95_m):>8} {_f(s.h_p99_m):>8} "
            f"{_f(s.h_worst_m):>8}  {nees:>18}  {cov:>23}"
        )
    lines.append("")
    for name in ("filtered", "smoothed", "baseline"):
        if name in ev.scores:
            ratios = " ".join(
                f"{axis} {_f(ev.scores[name].rms_enu_m[i] / raw.rms_enu_m[i], 3)}"
                for i, axis in enumerate(AXES)
            )
            lines.append(
                f"{name}_vs_raw_rms: {ratios} horizontal {_f(ev.ratio(name, 'rms_h_m'), 3)}"
            )
    for name, verdict in ev.verdicts.items():
        failed = ", ".join(f"{c.name} {_f(c.value)} > {_f(c.limit)}" for c in verdict.failed)
        lines.append(f"{name}_never_worse_than_raw: {'yes' if verdict.ok else 'no'}"
                     + (f" ({failed})" if failed else ""))  # fmt: skip
    worst = ev.scores["filtered"]
    if worst.worst_time_s is not None:
        from markovgps.daemon.service.gpsd_json import iso8601_ms

        lines.append(f"filtered_worst_epoch: {iso8601_ms(worst.worst_time_s)}")
    return lines


def _score_json(s: Score) -> dict[str, Any]:
    def clean(v: Any) -> Any:
        if isinstance(v, float):
            return v if math.isfinite(v) else None
        if isinstance(v, tuple):
            return [clean(x) for x in v]
        return v

    out: dict[str, Any] = {}
    for key in s.__dataclass_fields__:
        out[key] = clean(getattr(s, key))
    if s.coverage_enu is not None:
        out["coverage_probabilities"] = list(COVERAGE_PROBABILITIES)
    return out


def json_object(ev: Evaluation) -> dict[str, Any]:
    """The evaluation as JSON-able data."""
    return {
        "truth": ev.truth,
        "epochs": ev.epochs,
        "scores": {name: _score_json(s) for name, s in ev.scores.items()},
        "never_worse_than_raw": {
            name: {
                "ok": v.ok,
                "checks": [
                    {"name": c.name, "value": c.value, "limit": c.limit, "ok": c.ok}
                    for c in v.checks
                ],
            }
            for name, v in ev.verdicts.items()
        },
    }
