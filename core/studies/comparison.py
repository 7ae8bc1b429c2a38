"""The filter comparison behind ``markovgps simulate`` (the paper's Table 3, honestly).

A :class:`Scenario` fixes the true system, the measurement noise and the
epochs. :func:`compare` simulates seeded sessions and runs, on the same data:

* ``raw`` - the measured position;
* ``standard`` - the paper's 2-state filter, R = the designer's total-error
  choice: diag(sigma_u^2 + sigma_p^2, (beta sigma_u)^2 + sigma_v^2), or
  diag(sigma_u^2 + sigma_p^2, sigma_v^2) for a Doppler velocity;
* ``standard_tuned`` - the same 2-state filter with its position variance
  tuned, per axis, to minimise its *exact* expected error over the window
  (covariance analysis, so the tuning never sees the simulated data; golden
  section on log R). This is the best a 2-state filter can do, and at low
  vehicle dynamics it comes close to the augmented one: the paper's comparison
  flatters its method by pitting it against the untuned filter;
* ``augmented`` - the 4-state filter with the true models;
* ``smoother`` - the RTS smoother over the augmented filter.

No innovation gate runs, so the gains do not depend on the data and every
filter's achieved RMS can be set against its exact expected value
(``predicted_rms_m``). For the smoother, whose model is the truth's, that is
its own smoothed covariance (the diffuse prior makes it very slightly
conservative in the first minutes, long before the window).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..covariance_analysis import position_error_variance
from ..design import AxisDesign, BankDesign, VelocityModel
from ..errors import ModelError
from ..kalman import GainSchedule, gain_schedule, run_schedule
from ..models import ErrorModel, VehicleModel
from ..simulation import SimulatedSessions, simulate, truth_prior_covariance
from ..smoother import smooth, smoother_gains

FloatArray = NDArray[np.float64]

AXES = ("x", "y", "z")
FILTERS = ("raw", "standard", "standard_tuned", "augmented", "smoother")

#: Table 2 of the paper as printed (the y row holds a misprint, see MODEL.md).
PAPER_TABLE2 = (
    ErrorModel(0.01220, 37.419),
    ErrorModel(0.01380, 35.711),
    ErrorModel(0.01375, 52.528),
)


@dataclass(frozen=True)
class Scenario:
    """A simulated comparison: true models per axis, noise, epochs and the scored window."""

    name: str
    vehicle: VehicleModel
    errors: tuple[ErrorModel, ...] = PAPER_TABLE2
    velocity: VelocityModel = VelocityModel.PAPER
    sigma_p_m: float = 3.0
    sigma_v_mps: float = 0.1
    dt_s: float = 1.0
    epochs: int = 7200
    window_s: tuple[float, float] = (1800.0, 7200.0)
    initial_position_sigma_m: float = 100.0
    description: str = ""

    @property
    def truth(self) -> BankDesign:
        """The true system (augmented, true parameters)."""
        return BankDesign(tuple(AxisDesign(self.vehicle, e) for e in self.errors), self.velocity)

    @property
    def white_var(self) -> FloatArray:
        """White-noise variances per measurement row (m,)."""
        return np.tile([self.sigma_p_m**2, self.sigma_v_mps**2], len(self.errors))

    def sessions(self, seeds: Sequence[int], epochs: int | None = None) -> SimulatedSessions:
        """Seeded simulated sessions of this scenario: its truth, its prior on the truth,
        its white noise and dt, ``epochs`` epochs (the scenario's own when None)."""
        truth = self.truth
        return simulate(
            truth,
            initial_covariance=truth_prior_covariance(truth, self.initial_position_sigma_m),
            white_var=self.white_var,
            dt_s=self.dt_s,
            epochs=self.epochs if epochs is None else epochs,
            seeds=seeds,
        )

    def designer_standard_var(self) -> FloatArray:
        """The standard filter's R: total error variance per row (m,)."""
        rows = []
        for e in self.errors:
            vel_var = self.sigma_v_mps**2
            if self.velocity is VelocityModel.PAPER:
                vel_var += (e.beta_per_s * e.sigma_u_m) ** 2
            rows += [e.sigma_u_m**2 + self.sigma_p_m**2, vel_var]
        return np.array(rows)

    @property
    def standard_design(self) -> BankDesign:
        """The 2-state bank (same vehicle, no error state)."""
        return BankDesign(tuple(AxisDesign(self.vehicle) for _ in self.errors), self.velocity)

    @property
    def window_mask(self) -> NDArray[np.bool_]:
        """Epochs inside the scored window (T,)."""
        t = np.arange(self.epochs) * self.dt_s
        return (t >= self.window_s[0]) & (t < self.window_s[1])


SCENARIOS: dict[str, Scenario] = {
    "quasi-static": Scenario(
        "quasi-static",
        VehicleModel(0.05, 0.03),
        description="a nearly static antenna (the paper's setting), paper measurement model",
    ),
    "vehicle-doppler": Scenario(
        "vehicle-doppler",
        VehicleModel(0.02, 2.0),
        velocity=VelocityModel.DOPPLER,
        description="a road vehicle, velocity from Doppler (white error, independent of u)",
    ),
    "vehicle-paper": Scenario(
        "vehicle-paper",
        VehicleModel(0.02, 2.0),
        description="a road vehicle with the paper's measurement model (velocity = x' + u')",
    ),
}


@dataclass(frozen=True)
class FilterScore:
    """One filter on one axis: achieved RMS, exact expected RMS, NEES (None for raw), and the
    standard errors of the achieved figures across seeds (seeds are independent)."""

    rms_m: float
    predicted_rms_m: float | None = None
    nees: float | None = None
    rms_se_m: float = math.nan  # standard error of rms_m across seeds
    nees_se: float | None = None  # standard error of nees across seeds


@dataclass(frozen=True)
class Comparison:
    """Result of :func:`compare`: scores[axis][filter], plus the tuned R and one run's traces."""

    scenario: Scenario
    seeds: int
    scores: dict[str, dict[str, FilterScore]]
    tuned_position_sigma_m: tuple[float, ...]
    traces: dict[str, FloatArray] = field(
        default_factory=dict
    )  # filter -> (T, axes) errors, seed 0


def _golden_min_log(
    f: Callable[[FloatArray], FloatArray], lo: FloatArray, hi: FloatArray, iterations: int
) -> FloatArray:
    """Per-component golden-section minimum of a separable f on [lo, hi] (one f call a step)."""
    g = (math.sqrt(5.0) - 1.0) / 2.0
    a, b = lo.copy(), hi.copy()
    c = b - g * (b - a)
    d = a + g * (b - a)
    fc, fd = f(c), f(d)
    for _ in range(iterations):
        left = fc < fd  # the minimum lies in [a, d]: d <- c, new c; else c <- d, new d
        a = np.where(left, a, c)
        b = np.where(left, d, b)
        c_next = np.where(left, b - g * (b - a), d)
        d_next = np.where(left, c, a + g * (b - a))
        f_new = f(np.where(left, c_next, d_next))
        fc, fd = np.where(left, f_new, fd), np.where(left, fc, f_new)
        c, d = c_next, d_next
    return np.where(fc < fd, c, d)


def tune_standard_position_var(scenario: Scenario, iterations: int = 16) -> FloatArray:
    """Per-axis position variance (m^2) of the 2-state filter minimising its exact window RMS."""
    truth = scenario.truth
    P0 = truth_prior_covariance(truth, scenario.initial_position_sigma_m)
    dt = np.full(scenario.epochs, scenario.dt_s)
    base = scenario.designer_standard_var()
    window = scenario.window_mask
    design = scenario.standard_design

    def mean_var(log_r: FloatArray) -> FloatArray:
        r = base.copy()
        r[0::2] = 10.0**log_r
        sched = gain_schedule(design, dt, r)
        var = position_error_variance(truth, P0, scenario.white_var, dt, sched)
        return np.asarray(var[window].mean(axis=0), dtype=np.float64)

    lo = np.full(truth.n_axes, math.log10(scenario.sigma_p_m**2))
    hi = np.log10(base[0::2]) + 4.0
    return np.asarray(10.0 ** _golden_min_log(mean_var, lo, hi, iterations), dtype=np.float64)


def compare(
    scenario: Scenario,
    seeds: Sequence[int],
    *,
    chunk: int = 50,
    tuned_position_var: FloatArray | None = None,
) -> Comparison:
    """Simulate ``seeds`` and score every filter of :data:`FILTERS` per axis."""
    if not seeds:
        raise ModelError("compare needs at least one seed")
    truth = scenario.truth
    T = scenario.epochs
    dt = np.full(T, scenario.dt_s)
    P0 = truth_prior_covariance(truth, scenario.initial_position_sigma_m)
    window = scenario.window_mask
    if tuned_position_var is None:
        tuned_position_var = tune_standard_position_var(scenario)
    r_tuned = scenario.designer_standard_var()
    r_tuned[0::2] = tuned_position_var

    schedules: dict[str, GainSchedule] = {
        "standard": gain_schedule(scenario.standard_design, dt, scenario.designer_standard_var()),
        "standard_tuned": gain_schedule(scenario.standard_design, dt, r_tuned),
        "augmented": gain_schedule(truth, dt, scenario.white_var),
    }
    rts = smoother_gains(schedules["augmented"])

    per_seed_msq: dict[str, list[FloatArray]] = {f: [] for f in FILTERS}
    per_seed_nees: dict[str, list[FloatArray]] = {f: [] for f in FILTERS}
    traces: dict[str, FloatArray] = {}
    for start in range(0, len(seeds), chunk):
        sims = scenario.sessions(seeds[start : start + chunk], T)
        x_true = sims.true_position_m(truth)
        errors: dict[str, FloatArray] = {"raw": sims.z[..., 0::2] - x_true}
        variances: dict[str, FloatArray] = {}
        for name, sched in schedules.items():
            x_pred, x_filt = run_schedule(sched, sims.z)
            pos = sched.design.position_index
            errors[name] = x_filt[..., pos] - x_true
            variances[name] = sched.P_filt[:, pos, pos]
            if name == "augmented":
                xs = smooth(rts, x_pred, x_filt)
                errors["smoother"] = xs[..., pos] - x_true
                variances["smoother"] = rts.P_smooth[:, pos, pos]
        for name, err in errors.items():
            e2 = err[:, window, :] ** 2
            per_seed_msq[name].append(e2.mean(axis=1))
            if name in variances:
                per_seed_nees[name].append((e2 / variances[name][window]).mean(axis=1))
            if start == 0:
                traces[name] = err[0]

    predicted: dict[str, FloatArray] = {
        "raw": np.array(
            [math.sqrt(e.sigma_u_m**2 + scenario.sigma_p_m**2) for e in scenario.errors]
        )
    }
    for name, sched in schedules.items():
        var = position_error_variance(truth, P0, scenario.white_var, dt, sched)
        predicted[name] = np.sqrt(var[window].mean(axis=0))
    predicted["smoother"] = np.sqrt(
        rts.P_smooth[:, truth.position_index, truth.position_index][window].mean(axis=0)
    )

    scores: dict[str, dict[str, FilterScore]] = {}
    S = len(seeds)
    for a, axis in enumerate(AXES[: truth.n_axes]):
        scores[axis] = {}
        for name in FILTERS:
            msq = np.concatenate(per_seed_msq[name])[:, a]
            rms = math.sqrt(float(msq.mean()))
            # delta method: se(rms) = se(mean square) / (2 rms)
            rms_se = float(msq.std(ddof=1)) / math.sqrt(S) / (2.0 * rms) if S > 1 else math.nan
            nees = nees_se = None
            if per_seed_nees[name]:
                n = np.concatenate(per_seed_nees[name])[:, a]
                nees = float(n.mean())
                nees_se = float(n.std(ddof=1)) / math.sqrt(S) if S > 1 else math.nan
            scores[axis][name] = FilterScore(rms, float(predicted[name][a]), nees, rms_se, nees_se)
    return Comparison(
        scenario,
        len(seeds),
        scores,
        tuple(float(math.sqrt(v)) for v in tuned_position_var),
        traces,
    )
