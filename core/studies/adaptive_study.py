"""The study behind ``markovgps simulate --scenario adaptive-quasi-static``.

Six-hour seeded sessions of a :data:`~markovgps.core.studies.comparison.SCENARIOS` scenario. On the
same sessions (paired) run:

* ``known`` - the filter that knows the true models (gains by :func:`gain_schedule`, all
  seeds at once);
* for each starting guess (beta0, sigma_u0), the same on every axis: an
  :class:`~markovgps.core.adaptive.AdaptiveFilter` (the daemon's object, one per seed, with
  the innovation gate), whose vehicle and velocity models are the truth's.

Scores, pooled over seeds, the three axes and the window's epochs: ratio = RMS of the
adaptive filter's position error / RMS of the known filter's; NEES = mean of error^2 / the
adaptive filter's own position variance. Windows: hour 1 = [0, 1 h), hours 3-6 = [2 h, 6 h)
(the third to the sixth hour), hours 5-6 = [4 h, 6 h). The learned parameters are the
estimates at the end of the run, median over seeds, per axis.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..adaptive import (
    AdaptiveConfig,
    AdaptiveFilter,
    AxisEstimate,
    LagSums,
    LearnedModel,
    refit_axes,
    widen_for_swap,
)
from ..chi2 import chi2_quantile
from ..design import AxisDesign, BankDesign, VelocityModel
from ..errors import ModelError
from ..kalman import gain_schedule, run_schedule
from ..models import ErrorModel
from ..riccati import joseph_covariance
from ..simulation import simulate, truth_prior_covariance
from .comparison import Scenario

FloatArray = NDArray[np.float64]

#: Starting guesses (beta0 1/s, sigma_u0 m) of the issue.
GUESSES: tuple[tuple[float, float], ...] = (
    (0.005, 10.0),
    (0.005, 100.0),
    (0.05, 10.0),
    (0.05, 100.0),
)
#: Scored windows (s): name -> [start, end).
WINDOWS_S: dict[str, tuple[float, float]] = {
    "h1": (0.0, 3600.0),
    "h3_6": (7200.0, 21600.0),
    "h5_6": (14400.0, 21600.0),
}
#: The daemon's innovation gate probability.
GATE_PROBABILITY = 0.9999


@dataclass(frozen=True)
class GuessResult:
    """One starting guess, pooled over seeds. Per-axis tuples are (x, y, z).

    ``ratio``/``nees`` map a window name of :data:`WINDOWS_S` to the figure;
    ``beta_log_sd``/``sigma_u_log_sd`` are the spread of ln(estimate) over seeds,
    ``beta_log_se``/``sigma_u_log_se`` the median Cramer-Rao bound the estimator reports.
    """

    beta0_per_s: float
    sigma_u0_m: float
    ratio: dict[str, float]
    nees: dict[str, float]
    beta_final_per_s: tuple[float, ...]
    sigma_u_final_m: tuple[float, ...]
    beta_log_sd: tuple[float, ...]
    sigma_u_log_sd: tuple[float, ...]
    beta_log_se: tuple[float, ...]
    sigma_u_log_se: tuple[float, ...]
    swaps_median: float
    rejected_fraction: float


@dataclass(frozen=True)
class AdaptiveStudy:
    """Result of :func:`run_study`."""

    scenario: Scenario
    seeds: int
    epochs: int
    known_rms_m: dict[str, float]
    known_nees: dict[str, float]
    guesses: tuple[GuessResult, ...]
    seconds: float


def _window_masks(t_s: FloatArray) -> dict[str, NDArray[np.bool_]]:
    return {name: (t_s >= lo) & (t_s < hi) for name, (lo, hi) in WINDOWS_S.items()}


def run_adaptive(
    prior: BankDesign,
    z: FloatArray,
    r: FloatArray,
    dt_s: float,
    config: AdaptiveConfig | None = None,
    gate_probability: float | None = GATE_PROBABILITY,
) -> tuple[FloatArray, FloatArray, AdaptiveFilter]:
    """Run one adaptive filter over ``z`` (T, m): (position (T, axes), its variance, filter)."""
    af = AdaptiveFilter(prior, config, gate_probability=gate_probability)
    T = z.shape[0]
    pos_i = prior.position_index
    est = np.empty((T, prior.n_axes))
    var = np.empty((T, prior.n_axes))
    for k in range(T):
        af.step(dt_s, z[k], r)
        bank = af.bank
        est[k] = bank.x[pos_i]
        var[k] = bank.P[pos_i, pos_i]
    return est, var, af


@dataclass(frozen=True)
class BatchRun:
    """Result of :func:`run_adaptive_batch`: positions and own variances (S, T, axes), the
    final learned models (S,) and the gate rejections per seed (S,)."""

    position_m: FloatArray
    position_var_m2: FloatArray
    learned: tuple[LearnedModel, ...]
    rejected: NDArray[np.int64]


def _batch_filter(
    x: FloatArray,
    P: FloatArray,
    phi: FloatArray,
    q: FloatArray,
    H: FloatArray,
    r_axes: FloatArray,
    z: FloatArray,
    predict: bool,
    threshold: float,
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """One epoch of S x A independent 4-state filters with a joint gate per seed.

    x (S, A, n), P/phi/q (S, A, n, n), H (2, n), r_axes (A, 2), z (S, A, 2). The same
    recursion as KalmanBank (Joseph form; a rejected epoch is only predicted)."""
    if predict:
        x = np.einsum("sanm,sam->san", phi, x)
        P = phi @ P @ np.swapaxes(phi, -1, -2) + q
    y = z - x @ H.T
    PHt = P @ H.T
    S = H @ PHt
    S[..., 0, 0] += r_axes[:, 0]
    S[..., 1, 1] += r_axes[:, 1]
    det = S[..., 0, 0] * S[..., 1, 1] - S[..., 0, 1] * S[..., 1, 0]
    inv = np.empty_like(S)
    inv[..., 0, 0] = S[..., 1, 1] / det
    inv[..., 1, 1] = S[..., 0, 0] / det
    inv[..., 0, 1] = -S[..., 0, 1] / det
    inv[..., 1, 0] = -S[..., 1, 0] / det
    Sy = np.einsum("saij,saj->sai", inv, y)
    nis = np.einsum("sai,sai->s", y, Sy)
    accepted = nis <= threshold
    K = PHt @ inv
    x_new = x + np.einsum("saij,saj->sai", K, y)
    KT = np.swapaxes(K, -1, -2)
    RKT = r_axes[None, :, :, None] * KT
    P_new = joseph_covariance(P, KT, np.swapaxes(PHt, -1, -2), H, RKT)
    P_new = 0.5 * (P_new + np.swapaxes(P_new, -1, -2))
    acc = accepted[:, None, None]
    return (
        np.where(acc, x_new, x),
        np.where(acc[..., None], P_new, P),
        accepted,
    )


def run_adaptive_batch(
    prior: BankDesign,
    z: FloatArray,
    r: FloatArray,
    dt_s: float,
    config: AdaptiveConfig | None = None,
    gate_probability: float | None = GATE_PROBABILITY,
) -> BatchRun:
    """:class:`AdaptiveFilter` run on S sessions ``z`` (S, T, m) at once (fixed ``dt_s`` and
    ``r`` (m,), no gaps): the filters are batched, and the estimator and every decision are
    the same functions (:class:`LagSums` over S x axes columns, :func:`refit_axes`,
    :func:`widen_for_swap`, the replay of the first ``replay_s``). A test checks it against
    AdaptiveFilter seed by seed."""
    cfg = config if config is not None else AdaptiveConfig()
    S, T, _ = z.shape
    A = prior.n_axes
    n = prior.n_per_axis
    H = prior.axes[0].measurement_matrix(prior.velocity)
    r_axes = np.asarray(r, dtype=np.float64).reshape(A, 2)
    threshold = math.inf if gate_probability is None else chi2_quantile(gate_probability, 2 * A)
    compensate = (
        prior.velocity is VelocityModel.DOPPLER
        if cfg.compensate_motion is None
        else cfg.compensate_motion
    )
    zz = z.reshape(S, T, A, 2)
    errors = [tuple(ax.error for ax in prior.axes if ax.error is not None)] * S
    estimates = [
        tuple(AxisEstimate(e.beta_per_s, e.sigma_u_m, math.nan, math.inf, math.inf) for e in es)
        for es in errors
    ]
    fits = np.zeros(S, dtype=np.int64)
    swaps = np.zeros(S, dtype=np.int64)
    rejected = np.zeros(S, dtype=np.int64)
    phi = np.empty((S, A, n, n))
    q = np.empty((S, A, n, n))
    x0 = np.empty((A, n))
    P0 = np.empty((A, n, n))
    for a, ax in enumerate(prior.axes):
        phi[:, a], q[:, a] = ax.transition(dt_s)
        x0[a], P0[a] = ax.prior()
    x = np.broadcast_to(x0, (S, A, n)).copy()
    P = np.broadcast_to(P0, (S, A, n, n)).copy()
    sums = LagSums(S * A, cfg.grid_s, cfg.max_lag_s, cfg.lag_count)
    vel_var = np.tile(r_axes[:, 1], S)
    est = np.empty((S, T, A))
    var = np.empty((S, T, A))
    next_fit = cfg.first_fit_s
    frozen = np.zeros(S, dtype=bool)
    for k in range(T):
        x, P, acc = _batch_filter(x, P, phi, q, H, r_axes, zz[:, k], k > 0, threshold)
        rejected += ~acc
        t = k * dt_s
        if compensate:
            sums.add(t, zz[:, k, :, 0].reshape(-1), zz[:, k, :, 1].reshape(-1), vel_var)
        else:
            moving = np.einsum("sa,sa->s", x[:, :, 1], x[:, :, 1]) > cfg.freeze_speed_mps**2
            for started_moving in np.flatnonzero(moving & ~frozen).tolist():
                sums.break_continuity(slice(started_moving * A, (started_moving + 1) * A))
            frozen = moving
            pos = zz[:, k, :, 0].copy()
            pos[moving] = np.nan
            sums.add(t, pos.reshape(-1))
        if t >= next_fit:
            next_fit = t + min(cfg.refit_every_s, t)
            lags_s, gamma, pairs = sums.variogram()
            replay: list[int] = []
            for s_i in range(S):
                cols = slice(s_i * A, (s_i + 1) * A)
                span = float(sums.present[cols].max()) * cfg.grid_s
                estimates[s_i], new, changed, fitted = refit_axes(
                    lags_s, gamma[:, cols], pairs[:, cols], span, errors[s_i], estimates[s_i], cfg
                )
                fits[s_i] += int(fitted)
                if not changed:
                    continue
                swaps[s_i] += 1
                for a in changed:
                    old_ax = AxisDesign(prior.axes[a].vehicle, errors[s_i][a])
                    new_ax = AxisDesign(prior.axes[a].vehicle, new[a])
                    phi[s_i, a], q[s_i, a] = new_ax.transition(dt_s)
                    if t > cfg.replay_s:
                        P[s_i, a] = widen_for_swap(
                            P[s_i, a], old_ax, new_ax, prior.velocity, dt_s, r_axes[a], k + 1
                        )
                errors[s_i] = new
                if t <= cfg.replay_s:
                    replay.append(s_i)
            if replay:
                idx = np.array(replay)
                P0_new = np.empty((idx.size, A, n, n))
                for j, s_i in enumerate(replay):
                    for a in range(A):
                        P0_new[j, a] = AxisDesign(prior.axes[a].vehicle, errors[s_i][a]).prior()[1]
                xr = np.broadcast_to(x0, (idx.size, A, n)).copy()
                Pr = P0_new
                for kk in range(k + 1):
                    xr, Pr, _ = _batch_filter(
                        xr, Pr, phi[idx], q[idx], H, r_axes, zz[idx, kk], kk > 0, threshold
                    )
                x[idx], P[idx] = xr, Pr
        est[:, k] = x[:, :, 0]
        var[:, k] = P[:, :, 0, 0]
    span_s = sums.span_s
    learned = tuple(
        LearnedModel(estimates[s_i], errors[s_i], span_s, int(fits[s_i]), int(swaps[s_i]))
        for s_i in range(S)
    )
    return BatchRun(est, var, learned, rejected)


def run_study(
    scenario: Scenario,
    seeds: Sequence[int],
    *,
    guesses: Sequence[tuple[float, float]] = GUESSES,
    hours: float = 6.0,
    config: AdaptiveConfig | None = None,
    gate_probability: float | None = GATE_PROBABILITY,
    chunk: int = 25,
) -> AdaptiveStudy:
    """Simulate ``seeds`` for ``hours`` and score the adaptive filter from each guess."""
    if not seeds:
        raise ModelError("the study needs at least one seed")
    started = time.perf_counter()
    truth = scenario.truth
    dt = scenario.dt_s
    T = round(hours * 3600.0 / dt)
    t_s = np.arange(T, dtype=np.float64) * dt
    masks = _window_masks(t_s)
    P0 = truth_prior_covariance(truth, scenario.initial_position_sigma_m)
    known = gain_schedule(truth, np.full(T, dt), scenario.white_var)
    pos_i = truth.position_index
    var_known = known.P_filt[:, pos_i, pos_i]
    n_ax = truth.n_axes
    sq_known = dict.fromkeys(masks, 0.0)
    nees_known = dict.fromkeys(masks, 0.0)
    G = len(guesses)
    sq = [dict.fromkeys(masks, 0.0) for _ in range(G)]
    nees = [dict.fromkeys(masks, 0.0) for _ in range(G)]
    finals_b = np.empty((G, len(seeds), n_ax))
    finals_s = np.empty((G, len(seeds), n_ax))
    se_b = np.empty((G, len(seeds), n_ax))
    se_s = np.empty((G, len(seeds), n_ax))
    swaps = np.empty((G, len(seeds)))
    rejected = np.zeros(G)
    priors = [
        BankDesign(
            tuple(AxisDesign(ax.vehicle, ErrorModel(b0, s0)) for ax in truth.axes),
            truth.velocity,
        )
        for b0, s0 in guesses
    ]
    r = scenario.white_var
    for start in range(0, len(seeds), chunk):
        sims = simulate(
            truth,
            initial_covariance=P0,
            white_var=r,
            dt_s=dt,
            epochs=T,
            seeds=seeds[start : start + chunk],
        )
        x_true = sims.true_position_m(truth)
        _, x_filt = run_schedule(known, sims.z)
        err_known = x_filt[..., pos_i] - x_true
        for name, m in masks.items():
            sq_known[name] += float(np.sum(err_known[:, m] ** 2))
            nees_known[name] += float(np.sum(err_known[:, m] ** 2 / var_known[m]))
        for g, prior in enumerate(priors):
            run = run_adaptive_batch(prior, sims.z, r, dt, config, gate_probability)
            err = run.position_m - x_true
            for name, m in masks.items():
                sq[g][name] += float(np.sum(err[:, m] ** 2))
                nees[g][name] += float(np.sum(err[:, m] ** 2 / run.position_var_m2[:, m]))
            for j, learned in enumerate(run.learned):
                s_index = start + j
                finals_b[g, s_index] = [e.beta_per_s for e in learned.estimates]
                finals_s[g, s_index] = [e.sigma_u_m for e in learned.estimates]
                se_b[g, s_index] = [e.beta_log_se for e in learned.estimates]
                se_s[g, s_index] = [e.sigma_u_log_se for e in learned.estimates]
                swaps[g, s_index] = learned.swaps
            rejected[g] += float(run.rejected.sum())
    S = len(seeds)
    counts = {name: float(m.sum()) * S * n_ax for name, m in masks.items()}
    results = []
    for g, (b0, s0) in enumerate(guesses):
        results.append(
            GuessResult(
                beta0_per_s=b0,
                sigma_u0_m=s0,
                ratio={n: _sqrt_ratio(sq[g][n], sq_known[n]) for n in masks},
                nees={n: _ratio(nees[g][n], counts[n]) for n in masks},
                beta_final_per_s=tuple(float(v) for v in np.median(finals_b[g], axis=0)),
                sigma_u_final_m=tuple(float(v) for v in np.median(finals_s[g], axis=0)),
                beta_log_sd=_log_sd(finals_b[g]),
                sigma_u_log_sd=_log_sd(finals_s[g]),
                beta_log_se=tuple(float(v) for v in np.median(se_b[g], axis=0)),
                sigma_u_log_se=tuple(float(v) for v in np.median(se_s[g], axis=0)),
                swaps_median=float(np.median(swaps[g])),
                rejected_fraction=float(rejected[g]) / (S * T),
            )
        )
    return AdaptiveStudy(
        scenario=scenario,
        seeds=S,
        epochs=T,
        known_rms_m={n: _sqrt_ratio(sq_known[n], counts[n]) for n in masks},
        known_nees={n: _ratio(nees_known[n], counts[n]) for n in masks},
        guesses=tuple(results),
        seconds=time.perf_counter() - started,
    )


def _ratio(a: float, b: float) -> float:
    """a / b, NaN for an empty window."""
    return a / b if b > 0.0 else math.nan


def _sqrt_ratio(a: float, b: float) -> float:
    """sqrt(a / b), NaN for an empty window."""
    return math.sqrt(a / b) if b > 0.0 else math.nan


def _log_sd(values: FloatArray) -> tuple[float, ...]:
    """Standard deviation over seeds (axis 0) of ln values, per axis; NaN for one seed."""
    if values.shape[0] < 2:
        return tuple(math.nan for _ in range(values.shape[1]))
    return tuple(float(v) for v in np.std(np.log(values), axis=0, ddof=1))


#: ``markovgps simulate --scenario NAME``: the adaptive study of which base scenario.
ADAPTIVE_SCENARIOS: dict[str, str] = {
    "adaptive-quasi-static": "quasi-static",
    "adaptive-vehicle-doppler": "vehicle-doppler",
}


def study_json(name: str, study: AdaptiveStudy) -> dict[str, object]:
    """The ``--json`` object of an adaptive scenario (plain JSON values)."""
    truth = study.scenario.errors
    true_b = [e.beta_per_s for e in truth]
    true_s = [e.sigma_u_m for e in truth]

    def worst(est: tuple[float, ...], true: list[float]) -> float:
        return max(abs(e / t - 1.0) for e, t in zip(est, true, strict=True))

    return {
        "scenario": name,
        "seeds": study.seeds,
        "epochs": study.epochs,
        "windows_s": {k: list(v) for k, v in WINDOWS_S.items()},
        "known": {
            "rms_h1_m": study.known_rms_m["h1"],
            "rms_h3_6_m": study.known_rms_m["h3_6"],
            "rms_h5_6_m": study.known_rms_m["h5_6"],
            "nees_h3_6": study.known_nees["h3_6"],
        },
        "truth": {"beta_per_s": true_b, "sigma_u_m": true_s},
        "guesses": [
            {
                "beta0_per_s": g.beta0_per_s,
                "sigma_u0_m": g.sigma_u0_m,
                "ratio_h1": g.ratio["h1"],
                "ratio_h3_6": g.ratio["h3_6"],
                "ratio_h5_6": g.ratio["h5_6"],
                "nees_h1": g.nees["h1"],
                "nees_h3_6": g.nees["h3_6"],
                "beta_final_per_s": list(g.beta_final_per_s),
                "sigma_u_final_m": list(g.sigma_u_final_m),
                "beta_final_max_rel_err": worst(g.beta_final_per_s, true_b),
                "sigma_u_final_max_rel_err": worst(g.sigma_u_final_m, true_s),
                "beta_log_sd": list(g.beta_log_sd),
                "sigma_u_log_sd": list(g.sigma_u_log_sd),
                "beta_log_se": list(g.beta_log_se),
                "sigma_u_log_se": list(g.sigma_u_log_se),
                "swaps_median": g.swaps_median,
                "rejected_fraction": g.rejected_fraction,
            }
            for g in study.guesses
        ],
        "seconds": study.seconds,
    }


def study_table(name: str, study: AdaptiveStudy) -> str:
    """The readable table of an adaptive scenario."""
    sc = study.scenario
    k = study.known_rms_m
    lines = [
        f"scenario {name}: the self-calibrating filter on {sc.name} ({sc.description})",
        f"{study.seeds} seeds x {study.epochs} epochs at {sc.dt_s:g} s, paired with the filter "
        "that knows the true models; windows: hour 1 = [0, 1 h), hours 3-6 = [2 h, 6 h), "
        "hours 5-6 = [4 h, 6 h)",
        f"known-model RMS (m): hour 1 {k['h1']:.2f}, hours 3-6 {k['h3_6']:.2f}, "
        f"hours 5-6 {k['h5_6']:.2f}; its NEES over hours 3-6 {study.known_nees['h3_6']:.2f}",
        "",
        "ratio = adaptive RMS / known RMS, pooled over seeds, axes and epochs; NEES of the "
        "adaptive filter's own P",
        f"{'beta0 1/s':>10}{'sigma_u0 m':>11}{'h1':>7}{'h3-6':>7}{'h5-6':>7}{'NEES3-6':>8}"
        f"{'swaps':>6}  learned at the end (median): beta 1/s, sigma_u m per axis",
    ]
    for g in study.guesses:
        learned = ", ".join(
            f"{b:.4f}/{s:.1f}" for b, s in zip(g.beta_final_per_s, g.sigma_u_final_m, strict=True)
        )
        lines.append(
            f"{g.beta0_per_s:>10g}{g.sigma_u0_m:>11g}{g.ratio['h1']:7.3f}{g.ratio['h3_6']:7.3f}"
            f"{g.ratio['h5_6']:7.3f}{g.nees['h3_6']:8.2f}{g.swaps_median:6.0f}  {learned}"
        )
    truth = ", ".join(f"{e.beta_per_s:.4f}/{e.sigma_u_m:.1f}" for e in sc.errors)
    lines += ["", f"truth: {truth}", f"({study.seconds:.0f} s)"]
    return "\n".join(lines)
