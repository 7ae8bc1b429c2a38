"""The daemon's estimator on real receivers: Doppler-driven motion, a multi-scale error and
robust, per-row updates.

The model-matched filter of :mod:`.kalman` is optimal when the data follow its model; real
receivers do not (issue 9): vehicles brake at 8 m/s^2, Doppler solutions have outliers of
100 m/s, the position error is slow + fast + white + steps + multipath outliers. This module
is the filter the daemon runs on such data. It stays a linear Kalman filter (so the RTS
smoother applies to its forward pass, :func:`markovgps.core.smoother.rts`), with three
changes. (Which engine serves when, this one or the Kalman bank: the module docstring of
``markovgps.daemon.tracking.fix_filter``.) Its discretisations are the models' own: the
GM velocity and the slow GM2 by the closed forms of :mod:`.models`, the Singer block by
its Van Loan exponential (:func:`.models.van_loan`), the fast GM1 by exp(-dt/tau).

**State per axis** (east, north, up, independent), ``s = [motion | error]``:

* motion, one of
  - ``static``: ``[x]``, x' = 0 (a surveyed mast: the estimate converges to the
    correlation-weighted long-term mean);
  - ``gm-velocity``: ``[x, v]``, v' = -alpha v + w (MODEL.md section 3, the quasi-static
    antenna);
  - ``kinematic``: ``[x, v, a]``, the Singer manoeuvre model
    a' = -a / tau_a + w, E[w w] = 2 sigma_a^2 / tau_a, with ``sigma_a = max_accel / 2``
    (the vehicle's largest acceleration a 2-sigma event) and ``tau_a`` the duration of a
    manoeuvre (s). The Doppler velocity measures v: with sigma_v of cm/s-dm/s it pins v at
    every epoch, so x is propagated by the integral of the Doppler velocity (the
    position increment given v at both ends is uncertain by a few cm); a real braking or
    acceleration is a change of ``a`` that the model expects, not an outlier.
  **Standing still** (``kinematic`` only): when the horizontal Doppler speed is within
  ``still_sigma`` (3) sigma_v at both ends of an interval, the antenna stood still over
  it, and the interval is a zero-velocity step, x_k = x_{k-1}, v_k ~ N(0, bound^2), a_k
  from its stationary law (Phi = diag(1, 0, 0)). A parked car or a mast then averages
  its fixes like the ``static`` model (the Singer acceleration of max_accel / 2 over
  every second would random-walk the position by ~0.15 m a step), and the first
  interval whose end is moving is an ordinary Singer step, so a start is no outlier. The
  vertical axis follows the horizontal detector (NMEA gives no climb rate).
  **A speed bound** (``Motion.max_speed_mps``; the daemon sets 3 m/s vertically, a road
  vehicle's climb): where the receiver gives no velocity on the axis, each moving epoch
  takes the pseudo-measurement v = 0 with variance max_speed^2. Singer's velocity is a
  random walk; inferred from the heights of a few satellites (tens of metres of noise)
  alone it ran to 14 m/s and carried the served height hundreds of metres off. When motion
  resumes, an axis that measures no velocity restarts its error state: standing, the held
  position and the error were told apart only by their priors, and moving without a
  velocity the fixes alone carry the position (else a car's height drifts by metres from
  stop to stop). The part of a position row's variance that the receiver's own stated
  sigma adds above the model (urban multipath, :func:`.measurement.stated_position_variances`)
  is white only while the antenna moves: standing, the reflections stay where they are and
  the receiver's error with them, so n epochs into a stop that part counts n times
  (r_p = r_p,model + n r_stated, n capped at ``still_multipath_s`` (300 s) / dt, the
  satellites' own motion renewing the multipath over minutes): the stop's fixes together
  carry one sample of it, not n. (A car standing 100 s in Nagoya, its fixes 45-90 m high:
  averaged as white they pulled the height 28 m off while claiming 4 m.)
* error (MODEL.md section 2, plus a fast part), each optional:
  - slow GM2 ``[u, u']``, u'' + 2 beta u' + beta^2 u = w (beta, sigma_u);
  - fast GM1 ``[g]``, g' = -g / tau_f + w, stationary sigma_f.

Measurement rows per axis: position ``z_p = x + u + g + e_p`` (e_p white, variance r_p),
velocity ``z_v = v + e_v`` (a Doppler velocity; absent for ``static``).

**Robust per-row updates.** The rows are applied one by one (exact for a diagonal R: the
sequential scalar updates equal the joint one), velocity before position, each with its
own normalised innovation ``t = |y| / sqrt(h P h^T + r)``:

* a velocity innovation within ``max_accel * dt`` (what the vehicle can do between two
  epochs) has full weight; beyond it ``t`` is measured from that margin;
* Huber weight ``w = 1`` for ``t <= k``, ``w = k / t`` for ``k < t <= t_reject``, 0 beyond
  (the row is rejected); the row is then applied with ``r / w`` (iteratively reweighted
  least squares at one iteration). A position row's rejection threshold is measured on
  ``S + step_sigma^2``, so that a normal error step of the receiver is down-weighted, not
  discarded, even when the receiver smooths its fixes internally and r_p is centimetres.

**The Doppler velocity's own tests** (before its rows are applied; r << S for a Doppler
row, so down-weighting it by r / w would change nothing: a bad one must be caught or it
moves the state in full). A velocity row is not taken when

* it is *impossible*: |z_v - v_prev| > max_accel * dt + b sqrt(P_vv,prev + r_v), a change
  no vehicle makes between two epochs (v_prev, P_vv,prev: the last posterior; b is
  ``doppler_bound_sigma``, 4);
* or the epoch's *position contradicts* it: with y = (y_p, y_v) and S their joint 2 x 2
  innovation covariance, the position's innovation given the Doppler,
  y_p|v = y_p - S_pv / S_vv y_v (variance S_pp - S_pv^2 / S_vv), exceeds
  ``contradict_sigma`` while y_p alone is within ``huber_k`` and |y_p| < |y_p|v|: the fix
  shows the motion predicted without the Doppler, not the displacement the Doppler
  implies. A real braking moves both rows together as the Singer covariance links them,
  and passes. The last condition keeps one bad fix after an outage (the prediction then
  so uncertain that any fix is "within huber_k") from overruling the Doppler: a fix no
  nearer the prediction without the Doppler than the one with it shows nothing about it.

A receiver solves its three velocity components at once, so a bad horizontal component
discards the epoch's whole Doppler solution. After ``break_epochs`` consecutive rejected
Doppler velocities that agree with one another as a vehicle can, the estimate is what is
wrong: the velocity restarts from them (counted in ``reinits``).

**Model-break monitor.** An epoch whose position rows are outlying (``t > k_break`` on any
axis) is remembered with its innovation. After ``break_epochs`` consecutive outlying epochs
whose innovations agree with one another (spread within ``confirm_m``: the raw fixes
confirm each other, so this is no single bad fix):

* if the offset is one the error can make (within 4 sigma of its stationary spread plus a
  step), the error state restarts from its stationary law and absorbs it (``error_resets``);
* otherwise the position restarts from the raw fix (``reinits``), velocity kept.

Outlying fixes that scatter too widely to confirm each other stay rejected, unless
``drift_epochs`` (8) of them in a row lie on one side of the estimate (their mean offset
beyond ``confirm_m`` and 3 standard errors of their scatter): then the estimate is what is
wrong (it took one bad fix after an outage, or coasted on a bad velocity, and the
receiver's fixes scatter by tens of metres), and the position restarts at the prediction
moved by their median offset, with their scatter as its variance (``reinits``).

A single absurd fix is rejected and never moves the estimate; a restart takes its position
only from fixes that the following epochs confirm. So does the start: its first fix awaits
the next one, and a next fix beyond both ``break_sigma`` and ``confirm_m`` of it starts
the filter again from itself (``reinits``; a receiver's first fixes after a cold start are
often tens of metres off, and the next ones would otherwise be rejected as outliers of a
start nobody confirmed). So does an estimate that one fix moved by more than
``break_sigma`` sigmas of the receiver's whole error, sqrt(r_p + var_u + step_sigma^2):
after a gap the prediction can be so uncertain that any fix is taken in full, and the
estimate then rests on that one fix as a start does (a receiver's first fix after 9 s
without one, 190 m off, was held for four epochs with a 2 m sigma while the next fixes
scattered too widely to confirm each other). An estimate that awaits confirmation tests no
Doppler velocity against its position (it has none of its own to test with), and is
reported as such (:attr:`TrackerStep.unconfirmed`): the daemon serves it without a
position, so that a receiver's one bad fix after a start or a gap is never published as a
good one.

**The receiver's scale.** The white variance r_p of a position row is the caller's; where
the receiver states its own sigmas, the daemon sets it by
:func:`markovgps.core.measurement.stated_position_variances`,
r_p = sigma_stated^2 - var_u where the receiver states more than twice the model's
total, so that the row's total error
var_u + r_p is what the receiver states (a single-point fix in urban multipath: 4-30 m,
against a configured 1.5 m; the Doppler then carries the position between fixes, and a
multipath jump the Doppler contradicts is a Huber-weighted row, not an outlier that breaks
the model). The model-break monitor measures on the same scale: fixes confirm each other
within max(``confirm_m``, 2 sqrt(r_p)), and an offset is one the error can make when within
4 sqrt(max(var_u + step_sigma^2, r_p)). A receiver that states nothing has a configured r_p
of decimetres, below both, and keeps the configured thresholds.

**Innovation matching.** The model is a guess about a receiver nobody calibrated; the
position innovations say whether it holds. Per axis an exponential average (weight
``adapt_gain``) of the Huber-clipped normalised square ``min(t, k)^2`` (expectation about 1
when the model holds) is kept; while it stays above 1 the filter trusts its prediction
less: for a moving antenna a position random walk q_x (m^2/s, the part of the displacement
the Doppler velocity does not explain: latency, acceleration within an epoch) is raised,
for a static one (or one standing still over the interval) the white variance r_p is
scaled up (quantisation, internal smoothing).
Both fall back as the average drops below 1, never below their configured floor. So the
filter follows the raw fix where its model is wrong instead of serving worse than it.

"""

from __future__ import annotations

import enum
import functools
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .errors import ModelError
from .models import ErrorModel, VehicleModel, error_transition, van_loan, vehicle_transition

FloatArray = NDArray[np.float64]

#: Prior variance of a position nobody knows yet (m^2).
_DIFFUSE_M2 = 1.0e8


class MotionKind(enum.StrEnum):
    """The motion block of each axis (see the module docstring)."""

    STATIC = "static"
    GM_VELOCITY = "gm-velocity"
    KINEMATIC = "kinematic"


@dataclass(frozen=True, slots=True)
class Motion:
    """The antenna's motion per axis.

    ``velocity`` is used by ``gm-velocity``; ``max_accel_mps2`` (m/s^2) and
    ``manoeuvre_s`` (tau_a, s) by ``kinematic``; ``max_accel_mps2`` also bounds the
    velocity change taken at full weight.
    """

    kind: MotionKind
    velocity: VehicleModel | None = None
    max_accel_mps2: float = 8.0
    manoeuvre_s: float = 2.0
    #: a bound on the speed along this axis (m/s; None: none): where the receiver gives
    #: no velocity on it, a moving ``kinematic`` block takes the pseudo-measurement
    #: v = 0 +- max_speed_mps at each epoch (a road vehicle's climb rate, vertically)
    max_speed_mps: float | None = None

    def __post_init__(self) -> None:
        if self.kind is MotionKind.GM_VELOCITY and self.velocity is None:
            raise ModelError("gm-velocity motion needs a velocity model (alpha, sigma_x)")
        if not (self.max_accel_mps2 > 0.0 and math.isfinite(self.max_accel_mps2)):
            raise ModelError(f"max_accel_mps2 must be > 0, got {self.max_accel_mps2!r}")
        if not (self.manoeuvre_s > 0.0 and math.isfinite(self.manoeuvre_s)):
            raise ModelError(f"manoeuvre_s must be > 0, got {self.manoeuvre_s!r}")

    @property
    def n_states(self) -> int:
        """1, 2 or 3 states: [x], [x, v], [x, v, a]."""
        return {MotionKind.STATIC: 1, MotionKind.GM_VELOCITY: 2, MotionKind.KINEMATIC: 3}[self.kind]

    def transition(
        self, dt_s: float, still_mps: float | None = None
    ) -> tuple[FloatArray, FloatArray]:
        """(Phi, Q) of the motion block over ``dt_s`` (exact).

        ``still_mps``: the antenna stood still at both ends of the interval, its speed
        within ``still_mps`` (m/s). A ``kinematic`` block then takes the zero-velocity
        step: x_k = x_{k-1} (no displacement), v_k ~ N(0, still_mps^2) and a_k ~ its
        stationary law N(0, sigma_a^2), independent of the past:
        Phi = diag(1, 0, 0), Q = diag(0, still_mps^2, sigma_a^2).
        """
        if self.kind is MotionKind.STATIC:
            return np.ones((1, 1)), np.zeros((1, 1))
        if self.kind is MotionKind.GM_VELOCITY:
            assert self.velocity is not None
            return vehicle_transition(self.velocity, dt_s)
        tau = self.manoeuvre_s
        sigma_a = 0.5 * self.max_accel_mps2
        if still_mps is not None:
            return np.diag([1.0, 0.0, 0.0]), np.diag([0.0, still_mps**2, sigma_a**2])
        A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0 / tau]])
        return van_loan(A, 2.0 * sigma_a**2 / tau, dt_s)

    def prior(self) -> FloatArray:
        """Prior covariance of the motion block (position diffuse)."""
        n = self.n_states
        p = np.zeros((n, n))
        p[0, 0] = _DIFFUSE_M2
        if self.kind is MotionKind.GM_VELOCITY:
            assert self.velocity is not None
            p[1, 1] = self.velocity.sigma_x_mps**2
        elif self.kind is MotionKind.KINEMATIC:
            p[1, 1] = 30.0**2  # a road vehicle's speed, before the first Doppler velocity
            p[2, 2] = (0.5 * self.max_accel_mps2) ** 2
        return p


@dataclass(frozen=True, slots=True)
class ErrorComponents:
    """The receiver's position error on one axis: slow GM2 + fast GM1 (+ steps, + white in R).

    ``slow`` None or sigma 0: no GM2 states; ``fast_sigma_m`` 0: no GM1 state.
    ``step_sigma_m`` is the size of the receiver's error steps (satellite changes), m: it
    enters the robust test and the model-break monitor, not the state.
    """

    slow: ErrorModel | None = None
    fast_tau_s: float = 60.0
    fast_sigma_m: float = 0.0
    step_sigma_m: float = 1.0

    def __post_init__(self) -> None:
        if not (self.fast_tau_s > 0.0 and math.isfinite(self.fast_tau_s)):
            raise ModelError(f"fast_tau_s must be > 0, got {self.fast_tau_s!r}")
        for name in ("fast_sigma_m", "step_sigma_m"):
            v = getattr(self, name)
            if not (v >= 0.0 and math.isfinite(v)):
                raise ModelError(f"{name} must be >= 0, got {v!r}")

    @property
    def has_slow(self) -> bool:
        return self.slow is not None and self.slow.sigma_u_m > 0.0

    @property
    def has_fast(self) -> bool:
        return self.fast_sigma_m > 0.0

    @property
    def n_states(self) -> int:
        return 2 * self.has_slow + self.has_fast

    @property
    def variance_m2(self) -> float:
        """Stationary variance of the modelled error u + g (m^2)."""
        s = self.slow.sigma_u_m**2 if self.slow is not None and self.has_slow else 0.0
        return s + self.fast_sigma_m**2

    def transition(self, dt_s: float) -> tuple[FloatArray, FloatArray]:
        n = self.n_states
        phi, q = np.zeros((n, n)), np.zeros((n, n))
        i = 0
        if self.has_slow:
            assert self.slow is not None
            phi[:2, :2], q[:2, :2] = error_transition(self.slow, dt_s)
            i = 2
        if self.has_fast:
            e = math.exp(-dt_s / self.fast_tau_s)
            phi[i, i] = e
            q[i, i] = self.fast_sigma_m**2 * -math.expm1(-2.0 * dt_s / self.fast_tau_s)
        return phi, q

    def prior(self) -> FloatArray:
        n = self.n_states
        p = np.zeros((n, n))
        i = 0
        if self.has_slow:
            assert self.slow is not None
            p[:2, :2] = self.slow.stationary_covariance
            i = 2
        if self.has_fast:
            p[i, i] = self.fast_sigma_m**2
        return p


@dataclass(frozen=True, slots=True)
class Robustness:
    """The robust update's constants (dimensionless sigmas, epochs, metres)."""

    huber_k: float = 2.5
    reject_sigma: float = 8.0
    break_sigma: float = 4.0
    break_epochs: int = 3
    drift_epochs: int = 8
    confirm_m: float = 5.0
    adapt_gain: float = 0.02
    adapt_rate: float = 0.1
    still_sigma: float = 3.0
    #: how long a standing antenna's stated multipath stays one error (s; see "Standing
    #: still" in the module docstring)
    still_multipath_s: float = 300.0
    contradict_sigma: float = 3.5
    doppler_bound_sigma: float = 4.0


@dataclass(frozen=True)
class TrackerDesign:
    """Three axes: one motion model and one error model each.

    The layout (``n_per_axis``, ``offsets``, ``n_states``, the velocity indices) is
    computed once: the tracker reads it a dozen times per epoch."""

    motion: tuple[Motion, Motion, Motion]
    error: tuple[ErrorComponents, ErrorComponents, ErrorComponents]
    robust: Robustness = field(default_factory=Robustness)

    @property
    def step_var_m2(self) -> FloatArray:
        """The error steps' variance per axis (3,), m^2: ``step_sigma_m^2``."""
        return np.array([e.step_sigma_m**2 for e in self.error])

    @functools.cached_property
    def n_per_axis(self) -> tuple[int, ...]:
        return tuple(m.n_states + e.n_states for m, e in zip(self.motion, self.error, strict=True))

    @functools.cached_property
    def offsets(self) -> tuple[int, ...]:
        """First dense index of each axis."""
        out, k = [], 0
        for n in self.n_per_axis:
            out.append(k)
            k += n
        return tuple(out)

    @functools.cached_property
    def n_states(self) -> int:
        return sum(self.n_per_axis)

    @property
    def position_index(self) -> NDArray[np.intp]:
        return np.array(self.offsets, dtype=np.intp)

    @functools.cached_property
    def _velocity_indices(self) -> tuple[int | None, ...]:
        return tuple(
            o + 1 if m.n_states >= 2 else None
            for o, m in zip(self.offsets, self.motion, strict=True)
        )

    def velocity_index(self, axis: int) -> int | None:
        return self._velocity_indices[axis]

    def error_rows(self, axis: int) -> list[int]:
        """Dense indices of the error states the position row sees (u and g)."""
        base = self.offsets[axis] + self.motion[axis].n_states
        err = self.error[axis]
        rows = []
        if err.has_slow:
            rows.append(base)
        if err.has_fast:
            rows.append(base + 2 * err.has_slow)
        return rows

    def error_slice(self, axis: int) -> slice:
        base = self.offsets[axis] + self.motion[axis].n_states
        return slice(base, base + self.error[axis].n_states)

    def transition(
        self, dt_s: float, still_mps: float | None = None
    ) -> tuple[FloatArray, FloatArray]:
        """(Phi, Q) over ``dt_s`` (N x N, block-diagonal per axis); ``still_mps`` as in
        :meth:`Motion.transition` (all three axes: an antenna that stands still
        horizontally does not climb either)."""
        N = self.n_states
        phi, q = np.zeros((N, N)), np.zeros((N, N))
        for a, (m, e) in enumerate(zip(self.motion, self.error, strict=True)):
            o, nm, ne = self.offsets[a], m.n_states, e.n_states
            phi[o : o + nm, o : o + nm], q[o : o + nm, o : o + nm] = m.transition(dt_s, still_mps)
            if ne:
                s = slice(o + nm, o + nm + ne)
                phi[s, s], q[s, s] = e.transition(dt_s)
        return phi, q

    def prior(self, position_m: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:
        N = self.n_states
        x, P = np.zeros(N), np.zeros((N, N))
        for a, (m, e) in enumerate(zip(self.motion, self.error, strict=True)):
            o, nm = self.offsets[a], m.n_states
            P[o : o + nm, o : o + nm] = m.prior()
            if e.n_states:
                s = self.error_slice(a)
                P[s, s] = e.prior()
            if position_m is not None:
                x[o] = float(position_m[a])
        return x, P


@dataclass
class TrackerCounters:
    """What the robust updates did since start (cumulative, rows or epochs)."""

    downweighted_position: int = 0
    downweighted_velocity: int = 0
    rejected_position: int = 0
    rejected_velocity: int = 0
    error_resets: int = 0
    reinits: int = 0
    still_epochs: int = 0


@dataclass(frozen=True, slots=True)
class TrackerStep:
    """What one step did: per row [e pos, e vel, n pos, n vel, u pos, u vel] the
    innovation y (m, m/s; 0 where absent), its normalised size t and the weight applied
    (1 full, 0 rejected or absent); ``reinitialised`` True when this step restarted the
    filter (first fix, outage, model break). ``x_pred``/``P_pred``/``phi`` and the
    posterior ``x``/``P`` are the forward pass for the RTS smoother (N,), (N, N).
    ``unconfirmed`` True when the estimate rests on one fix that no other has confirmed
    yet (a start, or a fix that moved it by more than break_sigma; module docstring): the
    daemon serves such an epoch without a position."""

    innovation: FloatArray
    t: FloatArray
    weight: FloatArray
    reinitialised: bool
    error_reset: bool
    phi: FloatArray
    x_pred: FloatArray
    P_pred: FloatArray
    x: FloatArray
    P: FloatArray
    position_index: tuple[int, ...]
    unconfirmed: bool = False

    @property
    def accepted(self) -> bool:
        """False when every measured position row was rejected."""
        pos = self.weight[0::2]
        measured = self.t[0::2] >= 0.0
        return bool(not measured.any() or (pos[measured] > 0.0).any())

    @property
    def nis(self) -> float:
        """Sum of t^2 over the measured rows."""
        m = self.t >= 0.0
        return float(np.sum(self.t[m] ** 2))


@dataclass(frozen=True, slots=True, eq=False)
class TrackerForward:
    """The RTS smoother's share of one :class:`TrackerStep`, kept per axis block.

    The state is block-diagonal per axis: the transition is, every measurement row sums
    states of one axis, and the restarts and resets act per axis, so the covariance never
    couples the axes. A 24 h forward pass at 1 Hz therefore keeps, per epoch, only the
    blocks: ``packed`` holds, axis after axis, [x_pred (n), x (n), P_pred, P] with n =
    ``sizes[axis]`` and each covariance as its upper triangle (n (n + 1) / 2, row-major);
    ``phi`` (N, N) is the tracker's cached transition (shared, not copied).
    ``error_reset``/``reinitialised`` as in :class:`TrackerStep`.
    """

    phi: FloatArray
    packed: FloatArray
    sizes: tuple[int, ...]
    error_reset: bool
    reinitialised: bool

    @classmethod
    def of(
        cls, step: TrackerStep, sizes: tuple[int, ...], floor_var_m2: FloatArray | None = None
    ) -> TrackerForward:
        """``floor_var_m2`` (3,): the served position variance's floor at this step
        (:attr:`Tracker.reported_position_var_m2`; 0 where none), kept after the blocks."""
        parts: list[FloatArray] = []
        o = 0
        for n in sizes:
            s = slice(o, o + n)
            iu = np.triu_indices(n)
            parts += [step.x_pred[s], step.x[s], step.P_pred[s, s][iu], step.P[s, s][iu]]
            o += n
        parts.append(np.zeros(3) if floor_var_m2 is None else np.asarray(floor_var_m2))
        return cls(step.phi, np.concatenate(parts), sizes, step.error_reset, step.reinitialised)

    @property
    def floor_var_m2(self) -> FloatArray:
        """The served position variance's floor per axis at this step (3,), m^2."""
        return self.packed[-3:]

    @property
    def position_index(self) -> tuple[int, ...]:
        """The dense index of each axis's position (its block's first state)."""
        return tuple(int(v) for v in np.cumsum((0, *self.sizes[:-1])))

    def axis(self, axis: int) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """(phi (n, n), x_pred (n,), x (n,), P_pred (n, n), P (n, n)) of ``axis``'s block."""
        n, o = self.sizes[axis], self.position_index[axis]
        v = self.packed[None, axis_columns(self.sizes, axis)]
        x_pred, x, P_pred, P = axis_blocks(v, n)
        return self.phi[o : o + n, o : o + n], x_pred[0], x[0], P_pred[0], P[0]


def axis_columns(sizes: tuple[int, ...], axis: int) -> slice:
    """Where ``axis``'s block lies in :attr:`TrackerForward.packed` (2 n + n (n + 1))."""
    start = sum(2 * n + n * (n + 1) for n in sizes[:axis])
    n = sizes[axis]
    return slice(start, start + 2 * n + n * (n + 1))


def axis_blocks(
    packed: FloatArray, n: int
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """One axis's blocks of T steps, from its :func:`axis_columns` of their packed forward
    passes, ``packed`` (T, 2 n + n (n + 1)): (x_pred (T, n), x (T, n), P_pred (T, n, n),
    P (T, n, n)); the states are views of ``packed``, the covariances new arrays rebuilt
    symmetric from their upper triangles."""
    m = n * (n + 1) // 2
    return (
        packed[:, :n],
        packed[:, n : 2 * n],
        _symmetric(packed[:, 2 * n : 2 * n + m], n),
        _symmetric(packed[:, 2 * n + m :], n),
    )


def _fix_position(z: FloatArray) -> FloatArray:
    """The (3,) position rows of ``z`` (6,), 0 where absent: a restart's position (m)."""
    return np.array([0.0 if math.isnan(v) else float(v) for v in z[0::2]])


def _symmetric(upper: FloatArray, n: int) -> FloatArray:
    """The (T, n, n) symmetric matrices of their row-major upper triangles ``upper`` (T, m)."""
    out = np.empty((upper.shape[0], n, n))
    i, j = np.triu_indices(n)
    out[:, i, j] = upper
    out[:, j, i] = upper
    return out


class Tracker:
    """The online robust filter (see the module docstring); one :meth:`step` per epoch.

    ``outage_limit_s``: a dt longer than this restarts the filter.
    """

    def __init__(self, design: TrackerDesign, *, outage_limit_s: float = math.inf) -> None:
        self.design = design
        self.outage_limit_s = outage_limit_s
        self.counters = TrackerCounters()
        self._cache: dict[tuple[float, float | None], tuple[FloatArray, FloatArray]] = {}
        self._prev_vh: tuple[float, float] | None = None  # (speed, still bound) m/s
        self._has_kinematic = any(m.kind is MotionKind.KINEMATIC for m in design.motion)
        self.x, self.P = design.prior()
        self.started = False
        self.epochs = 0
        self.rejected = 0
        self.last_step: TrackerStep | None = None
        self.q_pos_m2_per_s = np.zeros(3)
        self.r_scale = np.ones(3)
        self._nis_avg = np.ones(3)
        self._outlying: list[FloatArray] = []
        self._unconfirmed = True  # the start's fix, until the next one agrees with it
        self._span_s = 0.0  # time since the last restart (s)
        self._still_span_s = 0.0  # time standing still without a break (s)
        self._stepped = np.zeros(3, dtype=bool)  # axes whose error state restarted since
        self._rejected_doppler: list[list[float]] = [[], [], []]  # per axis, m/s
        self._pos_rows = [
            [design.offsets[a], *design.error_rows(a)] for a in range(3)
        ]  # the dense states each position row sums

    # -- state management ------------------------------------------------------------
    def reset(self, position_m: FloatArray | None = None) -> None:
        """Restart from the prior; the first fix then awaits the next one's confirmation."""
        self.x, self.P = self.design.prior(position_m)
        self.started = False
        self._unconfirmed = True
        self._outlying = []
        self._span_s = 0.0
        self._still_span_s = 0.0
        self._stepped = np.zeros(3, dtype=bool)

    def start_from(self, x: FloatArray, P: FloatArray) -> None:
        """Take (``x`` (N,), ``P`` (N, N)) as the prior of the next epoch, which then only
        updates (no prediction): a saved state already predicted to that epoch."""
        self.x = np.array(x, dtype=np.float64)
        self.P = np.array(P, dtype=np.float64)
        self.started = False
        self._unconfirmed = False  # a saved state, checked against the first fix
        self._outlying = []

    def await_confirmation(self) -> None:
        """Treat the estimate as a start's: the next fix, if it does not confirm it
        (:meth:`_fix_outlying`), starts the filter again from itself (the receiver changed
        its kind of solution)."""
        self._unconfirmed = True

    def confirm(self) -> None:
        """The estimate is confirmed from outside (the receiver's last RTK fix agrees with
        the fix it started from): it no longer awaits the next fix."""
        self._unconfirmed = False

    def shift_position(self, delta_m: FloatArray) -> None:
        """Add ``delta_m`` (3,) to the position estimates (a change of the frame's origin)."""
        self.x[self.design.position_index] += delta_m

    def _resume_unmeasured(self, z: FloatArray) -> None:
        """Motion resumes after standing still: on each ``kinematic`` axis that measures no
        velocity this epoch (NMEA gives no climb rate), the error state restarts from its
        stationary law. Standing, the position held and the error were told apart only by
        their priors; moving without a velocity, the fixes alone carry the position, and an
        error estimate formed while standing would be served as a correction the data do
        not support (the height of a car would drift by metres from stop to stop)."""
        for a in range(3):
            vi = self.design.velocity_index(a)
            if (
                vi is None
                or not math.isnan(z[2 * a + 1])
                or self.design.motion[a].kind is not MotionKind.KINEMATIC
            ):
                continue
            self._reset_error_axis(a)

    def _reset_error_axis(self, a: int) -> None:
        s = self.design.error_slice(a)
        if s.stop == s.start:
            return
        self.x[s] = 0.0
        self.P[s, :] = 0.0
        self.P[:, s] = 0.0
        self.P[s, s] = self.design.error[a].prior()

    def reset_error_state(self) -> None:
        """The error states back to their stationary law, uncorrelated with the rest."""
        for a in range(3):
            self._reset_error_axis(a)

    def transition(
        self, dt_s: float, still_mps: float | None = None
    ) -> tuple[FloatArray, FloatArray]:
        key = (round(dt_s, 6), None if still_mps is None else round(still_mps, 3))
        hit = self._cache.get(key)
        if hit is None:
            if len(self._cache) > 64:
                self._cache.pop(next(iter(self._cache)))
            hit = self._cache[key] = self.design.transition(*key)
        return hit

    def _still_bound(self, z: FloatArray, r: FloatArray) -> float | None:
        """The stillness detector: the bound ``still_sigma`` x the Doppler's sigma (m/s)
        when the horizontal Doppler speed is within it at this epoch and at the previous
        one, else None. Both ends of the interval standing still, the antenna cannot have
        accelerated by more than about twice the bound over it."""
        prev, self._prev_vh = self._prev_vh, None
        if math.isnan(z[1]) or math.isnan(z[3]):
            return None
        bound = self.design.robust.still_sigma * math.sqrt(max(r[1], r[3]))
        speed = math.hypot(z[1], z[3])
        self._prev_vh = (speed, bound)
        if prev is None or speed > bound or prev[0] > prev[1]:
            return None
        return max(bound, prev[1])

    # -- read-outs ---------------------------------------------------------------------
    @property
    def position_m(self) -> FloatArray:
        return self.x[self.design.position_index]

    @property
    def velocity_mps(self) -> FloatArray:
        out = np.zeros(3)
        for a in range(3):
            i = self.design.velocity_index(a)
            if i is not None:
                out[a] = self.x[i]
        return out

    @property
    def error_m(self) -> FloatArray:
        """u + g per axis (3,)."""
        return np.array([sum(self.x[i] for i in self.design.error_rows(a)) for a in range(3)])

    @property
    def position_cov_m2(self) -> FloatArray:
        i = self.design.position_index
        return self.P[np.ix_(i, i)]

    # -- the step ----------------------------------------------------------------------
    def step(
        self,
        dt_s: float,
        z: FloatArray,
        r: FloatArray,
        stated_excess_m2: FloatArray | None = None,
    ) -> TrackerStep:
        """Predict over ``dt_s`` and update with ``z`` (6,), NaN where absent, white
        variances ``r`` (6,), rows [e pos, e vel, n pos, n vel, u pos, u vel].
        ``stated_excess_m2`` (3,): the part of each position row's variance in ``r`` that
        the receiver's own stated sigma adds (m^2, 0 where none:
        :func:`markovgps.core.measurement.stated_position_variances`); standing still it
        is counted as one error over the stop (module docstring, "Standing still")."""
        self.epochs += 1
        restart = not self.started or dt_s > self.outage_limit_s
        N = self.design.n_states
        still = self._still_bound(z, r)
        v_prev = self._velocity_posterior()
        if restart:
            self.reset(_fix_position(z))
            phi = np.eye(N)
            self.started = True
        else:
            phi, q = self.transition(dt_s, still)
            self._span_s += dt_s
            if still is None and self._still_span_s > 0.0:
                self._resume_unmeasured(z)
            self._still_span_s = self._still_span_s + dt_s if still is not None else 0.0
            self.x = phi @ self.x
            self.P = phi @ self.P @ phi.T + q
            if still is not None:
                self.counters.still_epochs += self._has_kinematic
            else:  # standing still, there is no displacement for q_x to stand for
                for a in range(3):
                    i = self.design.offsets[a]
                    self.P[i, i] += self.q_pos_m2_per_s[a] * dt_s
            if self._unconfirmed and self._fix_outlying(z, r):
                # the start's fix is one this fix does not confirm: start again from here
                self.counters.reinits += 1
                self.reset(_fix_position(z))
                phi = np.eye(N)
                self.started = restart = True
        x_pred, P_pred = self.x.copy(), self.P.copy()
        y_all, t_all, w_all = np.zeros(6), np.full(6, -1.0), np.zeros(6)
        rb = self.design.robust
        bad_doppler = set() if restart else self._bad_doppler(dt_s, z, r, v_prev)
        for a in range(3):
            vi = self.design.velocity_index(a)
            if vi is not None and not math.isnan(z[2 * a + 1]):
                if a in bad_doppler:  # recorded as a rejected row: its y and t, weight 0
                    y = float(z[2 * a + 1] - self.x[vi])
                    y_all[2 * a + 1] = y
                    t_all[2 * a + 1] = abs(y) / math.sqrt(self.P[vi, vi] + r[2 * a + 1])
                    self.counters.rejected_velocity += 1
                    continue
                margin = self.design.motion[a].max_accel_mps2 * max(dt_s, 1.0)
                y, t, w = self._robust_update([vi], z[2 * a + 1], r[2 * a + 1], margin, 0.0)
                y_all[2 * a + 1], t_all[2 * a + 1], w_all[2 * a + 1] = y, t, w
                if w == 0.0:
                    self.counters.rejected_velocity += 1
                elif w < 1.0:
                    self.counters.downweighted_velocity += 1
        for a in range(3):
            # an unmeasured velocity is bounded by the axis's speed limit (class Motion)
            vi, motion = self.design.velocity_index(a), self.design.motion[a]
            limit = motion.max_speed_mps
            moving = still is None and not restart and motion.kind is MotionKind.KINEMATIC
            if moving and vi is not None and limit is not None and math.isnan(z[2 * a + 1]):
                self._plain_update([vi], 0.0, limit * limit)
        if not restart:
            self._watch_velocity(dt_s, z, r, w_all)
        step_var = [self.design.error[a].step_sigma_m ** 2 for a in range(3)]
        measured = [not math.isnan(z[2 * a]) for a in range(3)]
        # the position rows: tested first against the same prediction, then applied
        outlying = False
        before_m = self.x[self.design.position_index[:2]].copy()
        for a in range(3):
            if not measured[a]:
                continue
            rows = self._pos_rows[a]
            r_p = r[2 * a] * self.r_scale[a]
            if still is not None and stated_excess_m2 is not None and stated_excess_m2[a] > 0:
                n = min(self._still_span_s, rb.still_multipath_s) / max(dt_s, 1e-3)
                r_p += float(stated_excess_m2[a]) * max(0.0, n - 1.0)
            y, t, w = self._robust_update(rows, z[2 * a], r_p, 0.0, step_var[a])
            if not restart:
                self._adapt(a, min(t, rb.huber_k) ** 2, still is not None)
            y_all[2 * a], t_all[2 * a], w_all[2 * a] = y, t, w
            if w == 0.0:
                self.counters.rejected_position += 1
            elif w < 1.0:
                self.counters.downweighted_position += 1
            if t > rb.break_sigma and not restart:
                outlying = True
        if not restart and any(measured[:2]):
            self._unconfirmed = self._rests_on_one_fix(before_m, r)
        error_reset = False
        if outlying:
            self._outlying.append(y_all[0::2].copy())
            if len(self._outlying) >= rb.break_epochs:
                action = self._model_break(z, r)
                error_reset = action == "error"
                restart = restart or action == "reinit"
        else:
            self._outlying = []
        if not any(measured[a] and w_all[2 * a] > 0.0 for a in range(3)) and any(measured):
            self.rejected += 1
        self.P = 0.5 * (self.P + self.P.T)
        self.last_step = TrackerStep(
            y_all, t_all, w_all, restart, error_reset, phi, x_pred, P_pred,
            self.x.copy(), self.P.copy(), self.design.offsets, self._unconfirmed,
        )  # fmt: skip
        return self.last_step

    @property
    def reported_position_var_m2(self) -> FloatArray:
        """The position's variance per axis (3,) as served: P's diagonal, except that a
        static axis whose error state restarted (an error step) reports at least the
        variance of the slow error's time average over the span since the filter started
        (:meth:`ErrorModel.mean_variance_m2`); a ``kinematic`` axis standing still, over
        the span it has stood still. Each restart draws u afresh, independent of
        the past, so in P every step counts as a new, independent sample of the error, and
        after n steps the position's variance is about sigma_u^2 / n: far below what
        averaging a slowly correlated error can give. The floor bounds what is claimed, not
        the gain (raising P itself would make the estimate follow the raw fixes).

        On top, every axis reports its error steps' variance ``step_sigma_m^2``
        (:attr:`TrackerDesign.step_var_m2`): the state does not carry the steps, and the
        error's level may have moved by one since the estimate last saw it."""
        return (
            np.maximum(np.diag(self.position_cov_m2), self.position_var_floor_m2)
            + self.design.step_var_m2
        )

    @property
    def position_var_floor_m2(self) -> FloatArray:
        """The floor of :attr:`reported_position_var_m2` per axis (3,), 0 where none."""
        out = np.zeros(3)
        for a in np.flatnonzero(self._stepped):
            err, kind = self.design.error[a], self.design.motion[a].kind
            span = self._span_s if kind is MotionKind.STATIC else self._still_span_s
            if err.slow is not None and span > 0.0 and kind is not MotionKind.GM_VELOCITY:
                out[a] = err.slow.mean_variance_m2(span)
        return out

    def _adapt(self, axis: int, clipped_t2: float, still: bool) -> None:
        """Innovation matching (module docstring): nudge q_x (moving) or r_p's scale (static,
        or standing ``still`` over this interval)."""
        rb = self.design.robust
        avg = self._nis_avg[axis] + rb.adapt_gain * (clipped_t2 - self._nis_avg[axis])
        self._nis_avg[axis] = avg
        # a dead band: the average of a chi-square(1) over ~1/adapt_gain epochs wanders by
        # about 0.15 when the model holds; only a clear excess raises the noise
        excess = avg - 1.5 if avg > 1.5 else min(0.0, avg - 1.0)
        factor = math.exp(rb.adapt_rate * excess)
        if still or self.design.motion[axis].kind is MotionKind.STATIC:
            self.r_scale[axis] = min(1e4, max(1.0, self.r_scale[axis] * factor))
        else:
            q = max(self.q_pos_m2_per_s[axis], 1e-4) * factor
            self.q_pos_m2_per_s[axis] = 0.0 if q <= 1e-4 else min(100.0, q)

    def _velocity_posterior(self) -> list[tuple[float, float] | None]:
        """Per axis (v, P_vv) of the last posterior (m/s, m^2/s^2), None without a velocity."""
        out: list[tuple[float, float] | None] = []
        for a in range(3):
            vi = self.design.velocity_index(a)
            out.append(None if vi is None else (float(self.x[vi]), float(self.P[vi, vi])))
        return out

    def _bad_doppler(
        self, dt_s: float, z: FloatArray, r: FloatArray, v_prev: list[tuple[float, float] | None]
    ) -> set[int]:
        """The axes whose Doppler velocity this epoch is not taken, by two tests:

        * impossible: between two epochs the velocity changes by at most
          ``max_accel * dt``, so |z_v - v_prev| > max_accel * dt
          + ``doppler_bound_sigma`` sqrt(P_vv,prev + r_v) is no manoeuvre (``v_prev``:
          the last posterior per axis, :meth:`_velocity_posterior`);
        * contradicted by this epoch's position (:meth:`_doppler_contradicted`).

        A receiver solves its three velocity components together, so a bad horizontal
        component discards the whole epoch's Doppler (all axes); a bad vertical one (its
        acceleration bound is an eighth of the horizontal) only the vertical row."""
        bad = set()
        for a in range(3):
            prev, vi = v_prev[a], self.design.velocity_index(a)
            if prev is None or vi is None or math.isnan(z[2 * a + 1]):
                continue
            bound = self.design.motion[a].max_accel_mps2 * dt_s + self._noise_bound(
                prev[1] + r[2 * a + 1]
            )
            if abs(z[2 * a + 1] - prev[0]) > bound or (
                not self._unconfirmed and self._doppler_contradicted(a, vi, z, r)
            ):
                bad.add(a)
        return {0, 1, 2} if bad & {0, 1} else bad

    def _noise_bound(self, var: float) -> float:
        """``doppler_bound_sigma`` sigmas of a velocity difference of variance ``var``, m/s."""
        return self.design.robust.doppler_bound_sigma * math.sqrt(var)

    def _watch_velocity(self, dt_s: float, z: FloatArray, r: FloatArray, w: FloatArray) -> None:
        """The velocity's model-break monitor: after ``break_epochs`` consecutive epochs whose
        Doppler velocity on an axis was rejected (weight ``w`` 0), while those Doppler
        velocities agree with one another as a vehicle can (each within
        ``max_accel * dt + doppler_bound_sigma sqrt(2 r_v)`` of the one before), the
        estimate is what is wrong: the axis's velocity restarts from the Doppler
        (v = z_v, P_vv = r_v) and its acceleration from its prior (one of ``reinits`` per
        epoch)."""
        rb = self.design.robust
        restarted = False
        for a in range(3):
            vi = self.design.velocity_index(a)
            if vi is None or math.isnan(z[2 * a + 1]):
                self._rejected_doppler[a] = []
                continue
            if w[2 * a + 1] > 0.0:
                self._rejected_doppler[a] = []
                continue
            run = self._rejected_doppler[a]
            bound = self.design.motion[a].max_accel_mps2 * dt_s + self._noise_bound(
                2 * r[2 * a + 1]
            )
            if run and abs(z[2 * a + 1] - run[-1]) > bound:
                run.clear()
            run.append(float(z[2 * a + 1]))
            if len(run) < rb.break_epochs:
                continue
            run.clear()
            restarted = True
            block = slice(vi, self.design.offsets[a] + self.design.motion[a].n_states)
            self.x[block] = 0.0
            self.P[block, :] = 0.0
            self.P[:, block] = 0.0
            self.P[block, block] = self.design.motion[a].prior()[1:, 1:]
            self.x[vi] = z[2 * a + 1]
            self.P[vi, vi] = r[2 * a + 1]
        self.counters.reinits += restarted

    def _doppler_contradicted(self, axis: int, vi: int, z: FloatArray, r: FloatArray) -> bool:
        """True when this epoch's position row contradicts the Doppler velocity of ``axis``
        and agrees with the motion predicted without it: a Doppler outlier, not a manoeuvre.

        With y = (y_p, y_v) the position and velocity innovations and S their 2 x 2
        covariance (S_pp = h_p P h_p^T + r_p, S_pv = h_p P e_v, S_vv = P_vv + r_v), the
        position's innovation given the Doppler is y_p|v = y_p - S_pv / S_vv y_v, of
        variance S_p|v = S_pp - S_pv^2 / S_vv. A real braking or acceleration moves both
        rows as the Singer covariance links them (y_p|v small); a bad Doppler velocity
        implies a displacement the position does not show:
        |y_p|v| / sqrt(S_p|v) > ``contradict_sigma`` while |y_p| / sqrt(S_pp) <= ``huber_k``.
        A receiver whose stated position sigmas are metres (urban multipath) cannot
        contradict a Doppler velocity this way, and keeps it."""
        if math.isnan(z[2 * axis]):
            return False
        rows = self._pos_rows[axis]
        P = self.P
        y_p, s_pp = self._position_innovation(axis, z, r)
        y_v = z[2 * axis + 1] - float(self.x[vi])
        s_pv = float(P[rows, vi].sum())
        s_vv = float(P[vi, vi]) + r[2 * axis + 1]
        rb = self.design.robust
        if y_p * y_p > rb.huber_k**2 * s_pp:
            return False
        s_cond = s_pp - s_pv * s_pv / s_vv
        y_cond = y_p - s_pv / s_vv * y_v
        if abs(y_p) >= abs(y_cond):
            return False  # the fix lies no nearer the motion predicted without the Doppler
        return bool(s_cond > 0.0 and y_cond * y_cond > rb.contradict_sigma**2 * s_cond)

    def _position_innovation(self, axis: int, z: FloatArray, r: FloatArray) -> tuple[float, float]:
        """(y, S) of ``axis``'s position row against the current state: y = z_p - h x (m),
        S = h P h^T + r_p (m^2), r_p with the axis's innovation-matching scale."""
        rows = self._pos_rows[axis]
        y = z[2 * axis] - float(self.x[rows].sum())
        return y, float(self.P[np.ix_(rows, rows)].sum()) + r[2 * axis] * self.r_scale[axis]

    def _fix_outlying(self, z: FloatArray, r: FloatArray) -> bool:
        """True when this epoch's horizontal fix does not confirm the prediction: on an axis
        it lies beyond both ``break_sigma`` (t = |y| / sqrt(h P h^T + r_p)) and
        ``confirm_m``, the distance within which fixes confirm each other (as in the
        model-break monitor: a receiver whose fixes jump by metres from second to second,
        more than the configured white noise, still confirms its start)."""
        rb = self.design.robust
        for a in range(2):
            if not math.isnan(z[2 * a]):
                y, s = self._position_innovation(a, z, r)
                if y * y > max(rb.break_sigma**2 * s, rb.confirm_m**2):
                    return True
        return False

    def _rests_on_one_fix(self, before_m: FloatArray, r: FloatArray) -> bool:
        """True when this epoch's fix moved the horizontal estimate (from ``before_m`` (2,),
        m) by more than ``break_sigma`` sigmas of the receiver's whole error,
        sqrt(r_p + var_u + step_sigma^2): the prediction was so uncertain (after a gap)
        that the estimate now rests on this one fix, as at a start, and it awaits the next
        fix's confirmation in the same way (module docstring)."""
        moved = self.x[self.design.position_index[:2]] - before_m
        for a in range(2):
            err = self.design.error[a]
            var = r[2 * a] * self.r_scale[a] + err.variance_m2 + err.step_sigma_m**2
            if moved[a] * moved[a] > self.design.robust.break_sigma**2 * var:
                return True
        return False

    def _fix_error_m2(self, axis: int, r: FloatArray) -> float:
        """The variance of one fix about the antenna on ``axis`` (m^2): its white row
        ``r`` plus the modelled error's stationary variance var_u."""
        return float(r[2 * axis]) + self.design.error[axis].variance_m2

    def _set_position(self, axis: int, position_m: float, var_m2: float) -> None:
        """Restart ``axis``'s position at ``position_m`` (m) with variance ``var_m2``,
        uncorrelated with the rest of the state (a re-initialisation)."""
        i = self.design.offsets[axis]
        self.x[i] = position_m
        self.P[i, :] = 0.0
        self.P[:, i] = 0.0
        self.P[i, i] = var_m2

    def _robust_update(
        self, rows: list[int], z: float, r: float, margin: float, extra_var: float
    ) -> tuple[float, float, float]:
        """One scalar row h = sum of the states ``rows``: returns (y, t, weight)."""
        x, P = self.x, self.P
        y = z - float(x[rows].sum())
        ph = P[:, rows].sum(axis=1)
        hph = float(ph[rows].sum())
        s = hph + r
        t = max(0.0, abs(y) - margin) / math.sqrt(s)
        rb = self.design.robust
        t_reject = max(0.0, abs(y) - margin) / math.sqrt(s + extra_var)
        if t_reject > rb.reject_sigma:
            return y, t, 0.0
        w = 1.0 if t <= rb.huber_k else rb.huber_k / t
        s_eff = hph + r / w
        k = ph / s_eff
        self.x = x + k * y
        self.P = P - k[:, None] * ph
        return y, t, w

    def _model_break(self, z: FloatArray, r: FloatArray) -> str:
        """Act on ``break_epochs`` outlying epochs: "none" when their fixes disagree (outliers:
        they stay rejected), "error" for an error reset, "reinit" for a re-init."""
        rb = self.design.robust
        recent = np.array(self._outlying[-rb.break_epochs :])
        spread = np.nanmax(np.abs(recent - np.nanmean(recent, axis=0)), axis=0)
        # fixes confirm each other within confirm_m, or within 2 sigma of their white error
        # when the receiver states a larger one (module docstring, "receiver's scale")
        confirm_m = max(rb.confirm_m, 2.0 * math.sqrt(max(r[0], r[2])))
        if np.nanmax(spread[:2]) > confirm_m:
            return self._one_sided_break(z, r, confirm_m)
        self._outlying = []
        offset = np.nan_to_num(np.nanmean(recent, axis=0))
        plausible = all(
            abs(offset[a])
            <= 4.0
            * math.sqrt(
                max(
                    self.design.error[a].variance_m2 + self.design.error[a].step_sigma_m ** 2,
                    0.0 if math.isnan(r[2 * a]) else r[2 * a],
                )
            )
            for a in range(3)
        )
        if plausible:
            self.reset_error_state()
            self._stepped[:] = True
            self.counters.error_resets += 1
            for a in range(3):
                if not math.isnan(z[2 * a]):
                    self._plain_update(self._pos_rows[a], z[2 * a], r[2 * a])
            return "error"
        # re-init: the position from the raw fix, error at its prior; motion rates kept
        self.counters.reinits += 1
        self.reset_error_state()
        for a in range(3):
            if not math.isnan(z[2 * a]):
                self._set_position(a, z[2 * a], self._fix_error_m2(a, r))
        return "reinit"

    def _one_sided_break(self, z: FloatArray, r: FloatArray, confirm_m: float) -> str:
        """Outlying fixes that scatter too widely to confirm each other ("none": they stay
        rejected), unless ``drift_epochs`` of them in a row lie on one side of the
        estimate: a horizontal mean offset beyond both ``confirm_m`` and 3 standard errors
        of their scatter. Then the estimate is what is wrong (it coasted on a bad velocity,
        or took one bad fix after an outage): the position restarts at the prediction
        moved by the window's median offset, as uncertain as the fixes scatter
        (``reinits``)."""
        rb = self.design.robust
        self._outlying = self._outlying[-rb.drift_epochs :]
        window = np.array(self._outlying)
        n = len(window)
        if n < rb.drift_epochs:
            return "none"
        mean = np.nanmean(window[:, :2], axis=0)
        sd = np.nanstd(window[:, :2], axis=0, ddof=1)
        if not np.any(np.abs(mean) > np.maximum(confirm_m, 3.0 * sd / math.sqrt(n))):
            return "none"
        self._outlying = []
        self.counters.reinits += 1
        self.reset_error_state()
        for a in range(3):
            column = window[:, a]
            if math.isnan(z[2 * a]) or np.isnan(column).all():
                continue
            i = self.design.offsets[a]
            scatter = float(np.nanvar(column, ddof=1)) if np.isfinite(column).sum() > 1 else 0.0
            self._set_position(
                a,
                float(self.x[i]) + float(np.nanmedian(column)),
                max(scatter, self._fix_error_m2(a, r)),
            )
        return "reinit"

    def _plain_update(self, rows: list[int], z: float, r: float) -> None:
        y = z - float(self.x[rows].sum())
        ph = self.P[:, rows].sum(axis=1)
        k = ph / (float(ph[rows].sum()) + r)
        self.x = self.x + k * y
        self.P = self.P - k[:, None] * ph
