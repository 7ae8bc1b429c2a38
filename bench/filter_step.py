"""Cost per epoch of markovgps's filter against FilterPy, measured in the same run.

The model is the 3-axis augmented filter of the quasi-static scenario (12
states, 6 measurement rows); the data are a simulated session, so the gate
(chi-square, p = 0.9999) passes as it would live. Prints ``name: value`` lines:

* ``filterpy_us_per_epoch``: FilterPy's ``KalmanFilter`` (12 states): predict,
  then update with this epoch's R;
* ``general_us_per_epoch`` / ``speedup_vs_filterpy_general``: our online step
  on the general path: R changes every epoch (it does live, from GST), dt comes
  from the receiver: 1 s mostly, repeated values hit the cache, every 200th
  epoch a 3 s gap rediscretises;
* ``fixed_rate_us_per_epoch`` / ``speedup_vs_filterpy_fixed_rate``: our online
  step once dt and R repeat and P has converged (the steady-state step);
* ``batch_epochs_per_s``: filtering a 24 h, 1 Hz session in one call
  (:func:`markovgps.core.batch.filter_session`), gains included (after one untimed
  call: the first call of a process pays for its memory and a cold CPU);
* ``adaptive_cost_vs_general_3h``: the self-calibrating filter
  (:class:`markovgps.core.adaptive.AdaptiveFilter`, from a wrong guess) against the plain
  step on the same 3 h session, general path, refits and the first 20 minutes'
  re-filtering included (target: at most 2).

Each figure is the median over ``--rounds`` rounds, peers interleaved, so that
the machine's load affects both sides alike.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from filterpy.kalman import KalmanFilter

from markovgps.core.adaptive import AdaptiveConfig, AdaptiveFilter
from markovgps.core.batch import filter_session
from markovgps.core.design import AxisDesign, BankDesign
from markovgps.core.kalman import KalmanBank
from markovgps.core.models import ErrorModel
from markovgps.core.studies.comparison import SCENARIOS

GATE = 0.9999


def _session(epochs: int, seed: int) -> np.ndarray:
    return np.asarray(SCENARIOS["quasi-static"].sessions([seed], epochs).z[0])


def time_filterpy(z: np.ndarray, r: np.ndarray) -> float:
    """Seconds per epoch of FilterPy's KalmanFilter with a new R every epoch."""
    design = SCENARIOS["quasi-static"].truth
    kf = KalmanFilter(dim_x=design.n_states, dim_z=design.n_meas)
    phi, q = design.transition(1.0)
    kf.F, kf.Q, kf.H = phi, q, design.H
    x0, p0 = design.prior()
    kf.x, kf.P = x0[:, None], p0
    t0 = time.perf_counter()
    for k in range(z.shape[0]):
        kf.predict()
        kf.update(z[k][:, None], R=np.diag(r[k]))
    return (time.perf_counter() - t0) / z.shape[0]


def time_general(z: np.ndarray, r: np.ndarray) -> float:
    """Seconds per epoch of KalmanBank.step with a new R every epoch and occasional gaps."""
    bank = KalmanBank(SCENARIOS["quasi-static"].truth, gate_probability=GATE)
    dts = [3.0 if k % 200 == 199 else 1.0 for k in range(z.shape[0])]
    t0 = time.perf_counter()
    for k in range(z.shape[0]):
        bank.step(dts[k], z[k], r[k])
    return (time.perf_counter() - t0) / z.shape[0]


def time_adaptive(z: np.ndarray, r: np.ndarray) -> float:
    """Seconds per epoch of AdaptiveFilter.step on the general path, from a wrong guess."""
    truth = SCENARIOS["quasi-static"].truth
    guess = BankDesign(
        tuple(AxisDesign(a.vehicle, ErrorModel(0.005, 100.0)) for a in truth.axes), truth.velocity
    )
    af = AdaptiveFilter(guess, AdaptiveConfig(first_fit_s=300.0), gate_probability=GATE)
    dts = [3.0 if k % 200 == 199 else 1.0 for k in range(z.shape[0])]
    t0 = time.perf_counter()
    for k in range(z.shape[0]):
        af.step(dts[k], z[k], r[k])
    return (time.perf_counter() - t0) / z.shape[0]


def time_fixed(bank: KalmanBank, z: np.ndarray, r: np.ndarray) -> float:
    """Seconds per epoch of KalmanBank.step in its steady state (dt and R repeat)."""
    t0 = time.perf_counter()
    for k in range(z.shape[0]):
        bank.step(1.0, z[k], r)
    return (time.perf_counter() - t0) / z.shape[0]


def main() -> None:
    """Run the rounds and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--epochs", type=int, default=2000, help="epochs per timed round")
    args = parser.parse_args()

    sc = SCENARIOS["quasi-static"]
    rng = np.random.default_rng(7)
    warm = 40_000
    fixed_epochs = 10 * args.epochs  # the fixed-rate step is short: time ten times more
    z_all = _session(warm + args.rounds * fixed_epochs, seed=7)
    # R as a receiver's GST would move it: +-20 % around the nominal white variances
    r_var = sc.white_var * rng.uniform(0.8, 1.2, size=(args.epochs, sc.truth.n_meas))

    steady = KalmanBank(sc.truth, gate_probability=GATE)
    for k in range(warm):
        steady.step(1.0, z_all[k], sc.white_var)
    if not steady.steady:
        raise SystemExit("the filter did not reach its steady state during the warm-up")

    fp, gen, fix = [], [], []
    ada: list[float] = []
    for i in range(args.rounds):
        stretch = z_all[warm + i * fixed_epochs : warm + (i + 1) * fixed_epochs]
        chunk = stretch[: args.epochs]
        fp.append(time_filterpy(chunk, r_var))
        gen.append(time_general(chunk, r_var))
        fix.append(time_fixed(steady, stretch, sc.white_var))  # continues the warm-up's data
    t_fp, t_gen, t_fix = (statistics.median(v) for v in (fp, gen, fix))

    # self-calibration over a 3 h session (refits and the early re-filtering included),
    # against the plain filter on the same epochs
    hours3 = z_all[:10_800]
    r3 = np.resize(r_var, (hours3.shape[0], r_var.shape[1]))
    for i in range(5):  # pairs in alternating order, so that a drift of the machine cancels
        if i % 2:
            t_plain = time_general(hours3, r3)
            ada.append(time_adaptive(hours3, r3) / t_plain)
        else:
            t_self = time_adaptive(hours3, r3)
            ada.append(t_self / time_general(hours3, r3))
    adaptive_ratio = statistics.median(ada)

    day = _session(86_400, seed=11)
    filter_session(sc.truth, np.ones(day.shape[0]), day, sc.white_var)  # warm-up, untimed
    batch = []
    for _ in range(max(5, args.rounds)):
        t0 = time.perf_counter()
        filter_session(sc.truth, np.ones(day.shape[0]), day, sc.white_var)
        batch.append(time.perf_counter() - t0)
    t_batch = statistics.median(batch)

    print(f"rounds: {args.rounds}")
    print(f"filterpy_us_per_epoch: {t_fp * 1e6:.1f}")
    print(f"general_us_per_epoch: {t_gen * 1e6:.1f}")
    print(f"fixed_rate_us_per_epoch: {t_fix * 1e6:.2f}")
    print(f"speedup_vs_filterpy_general: {t_fp / t_gen:.2f}")
    print(f"speedup_vs_filterpy_fixed_rate: {t_fp / t_fix:.1f}")
    print(f"adaptive_cost_vs_general_3h: {adaptive_ratio:.2f}")
    print(f"batch_seconds_24h: {t_batch:.3f}")
    print(f"batch_epochs_per_s: {day.shape[0] / t_batch:,.0f}")


if __name__ == "__main__":
    main()
