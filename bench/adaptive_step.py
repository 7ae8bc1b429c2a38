"""Cost per epoch of the self-calibrating filter against the plain KalmanBank, same run.

Data: one simulated quasi-static session (the scenario of ``markovgps simulate --scenario
adaptive-quasi-static``), 1 Hz, ``--hours`` long. Each round filters the whole session
twice, interleaved, from the start: with a plain :class:`KalmanBank` that knows the true
models, and with an :class:`AdaptiveFilter` started from the guess (0.005 1/s, 100 m). Both
run the daemon's innovation gate. Prints ``name: value`` lines (medians over rounds):

* ``plain_us_per_epoch``, ``adaptive_us_per_epoch`` and ``adaptive_over_plain``: the whole
  session (refits, swaps, the early replays included);
* ``plain_late_us_per_epoch``, ``adaptive_late_us_per_epoch``, ``adaptive_over_plain_late``:
  the last hour only (after the replay window, when both are in their long-run regime);
* ``lag_sums_us_per_epoch``: the estimator's per-epoch share alone (LagSums.add);
* ``refit_ms``: the median cost of one refit (variogram, three fits, uncertainty);
* ``plain_steady_at_end`` / ``adaptive_steady_at_end``: whether each bank ended on its
  steady-state path (1 = yes).
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import numpy as np

from markovgps.core.adaptive import AdaptiveFilter, LagSums
from markovgps.core.design import AxisDesign, BankDesign
from markovgps.core.kalman import KalmanBank
from markovgps.core.models import ErrorModel
from markovgps.core.studies.comparison import SCENARIOS

GATE = 0.9999


def _run(
    fn: Callable[[float, np.ndarray, np.ndarray], object],
    z: np.ndarray,
    r: np.ndarray,
    late_from: int,
) -> tuple[float, float]:
    """(whole-session, late-part) seconds per epoch of ``fn(dt, z, r)`` over ``z``."""
    T = z.shape[0]
    t0 = time.perf_counter()
    for k in range(late_from):
        fn(1.0, z[k], r)
    t1 = time.perf_counter()
    for k in range(late_from, T):
        fn(1.0, z[k], r)
    t2 = time.perf_counter()
    return (t2 - t0) / T, (t2 - t1) / (T - late_from)


def main() -> None:
    """Run the rounds and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--hours", type=float, default=3.0)
    args = parser.parse_args()

    sc = SCENARIOS["quasi-static"]
    truth = sc.truth
    T = round(args.hours * 3600)
    z = np.asarray(sc.sessions([7], T).z[0])
    r = sc.white_var
    prior = BankDesign(
        tuple(AxisDesign(ax.vehicle, ErrorModel(0.005, 100.0)) for ax in truth.axes),
        truth.velocity,
    )
    late_from = max(T - 3600, 0)
    plain, plain_late, adapt, adapt_late, sums_cost = [], [], [], [], []
    refits: list[float] = []
    plain_steady = adaptive_steady = False
    for _ in range(args.rounds):
        bank = KalmanBank(truth, gate_probability=GATE)
        whole, late = _run(bank.step, z, r, late_from)
        plain.append(whole)
        plain_late.append(late)
        plain_steady = bank.steady

        af = AdaptiveFilter(prior, gate_probability=GATE)
        whole, late = _run(af.step, z, r, late_from)
        adapt.append(whole)
        adapt_late.append(late)
        adaptive_steady = af.bank.steady
        for _ in range(3):
            t0 = time.perf_counter()
            af.refit()
            refits.append(time.perf_counter() - t0)

        sums = LagSums(truth.n_axes, 1.0, 3000.0, 64)
        pos = z[:, 0::2]
        t0 = time.perf_counter()
        for k in range(T):
            sums.add(float(k), pos[k])
        sums_cost.append((time.perf_counter() - t0) / T)

    med = statistics.median
    print(f"rounds: {args.rounds}")
    print(f"epochs: {T}")
    print(f"plain_us_per_epoch: {med(plain) * 1e6:.1f}")
    print(f"adaptive_us_per_epoch: {med(adapt) * 1e6:.1f}")
    print(f"adaptive_over_plain: {med(a / p for a, p in zip(adapt, plain, strict=True)):.2f}")
    print(f"plain_late_us_per_epoch: {med(plain_late) * 1e6:.1f}")
    print(f"adaptive_late_us_per_epoch: {med(adapt_late) * 1e6:.1f}")
    ratios_late = [a / p for a, p in zip(adapt_late, plain_late, strict=True)]
    print(f"adaptive_over_plain_late: {med(ratios_late):.2f}")
    print(f"lag_sums_us_per_epoch: {med(sums_cost) * 1e6:.1f}")
    print(f"refit_ms: {med(refits) * 1e3:.2f}")
    print(f"plain_steady_at_end: {int(plain_steady)}")
    print(f"adaptive_steady_at_end: {int(adaptive_steady)}")


if __name__ == "__main__":
    main()
