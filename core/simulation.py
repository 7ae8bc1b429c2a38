"""Seeded simulation of truth + correlated error + white noise (MODEL.md sections 2, 3, 5).

The true system is an augmented :class:`~markovgps.core.design.BankDesign`
(its vehicle and error models are the truth). Each seed has its own
``numpy.random.Generator``, so a seed's session does not depend on how many
other seeds are simulated with it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .design import BankDesign
from .errors import ModelError
from .models import ErrorModel, error_transition

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SimulatedSessions:
    """Simulated sessions, one per seed.

    ``t_s`` (T,) epoch times; ``states`` (S, T, N) true augmented states
    [x, x', u, u'] per axis; ``z`` (S, T, m) measurements [position, velocity]
    per axis; ``seeds`` (S,).
    """

    t_s: FloatArray
    states: FloatArray
    z: FloatArray
    seeds: tuple[int, ...]

    def true_position_m(self, truth: BankDesign) -> FloatArray:
        """True antenna position per axis (S, T, axes)."""
        return self.states[..., truth.position_index]


def psd_sqrt(a: FloatArray) -> FloatArray:
    """A square root L (L L^T = a) of a symmetric positive semi-definite matrix."""
    w, v = np.linalg.eigh(0.5 * (a + a.T))
    return np.asarray(v * np.sqrt(np.clip(w, 0.0, None)), dtype=np.float64)


def truth_prior_covariance(truth: BankDesign, position_sigma_m: float) -> FloatArray:
    """Covariance of the true initial state: x ~ N(0, sigma^2), x' ~ N(0, sigma_x^2),
    [u, u'] stationary."""
    _, p0 = truth.prior()
    p0[truth.position_index, truth.position_index] = position_sigma_m**2
    return p0


def simulate(
    truth: BankDesign,
    *,
    initial_covariance: FloatArray,
    white_var: FloatArray,
    dt_s: float,
    epochs: int,
    seeds: Sequence[int],
) -> SimulatedSessions:
    """Simulate ``len(seeds)`` sessions of ``epochs`` epochs at a fixed ``dt_s``.

    ``white_var`` (m,) is the variance of the white measurement noise V per
    row; the measurement is z = H s + V with the truth's H.
    """
    if not truth.augmented:
        raise ModelError("the true system must carry the error state (an augmented design)")
    if epochs < 1:
        raise ModelError(f"epochs must be >= 1, got {epochs}")
    N, m = truth.n_states, truth.n_meas
    phi, q = truth.transition(dt_s)
    q_sqrt = psd_sqrt(q)
    p0_sqrt = psd_sqrt(initial_covariance)
    v_sigma = np.sqrt(np.asarray(white_var, dtype=np.float64))
    S = len(seeds)
    w = np.empty((S, epochs, N))
    v = np.empty((S, epochs, m))
    s0 = np.empty((S, N))
    for i, seed in enumerate(seeds):
        rng = np.random.default_rng(seed)
        s0[i] = p0_sqrt @ rng.standard_normal(N)
        w[i] = rng.standard_normal((epochs, N)) @ q_sqrt.T
        v[i] = rng.standard_normal((epochs, m)) * v_sigma
    states = np.empty((S, epochs, N))
    s = s0
    states[:, 0] = s
    phi_t = phi.T
    for k in range(1, epochs):
        s = s @ phi_t + w[:, k]
        states[:, k] = s
    z = states @ truth.H.T + v
    t_s = np.arange(epochs, dtype=np.float64) * dt_s
    return SimulatedSessions(t_s, states, z, tuple(int(x) for x in seeds))


class StreamingSimulator:
    """One seeded session, generated block by block without end (for the ``sim:`` receiver).

    The same model as :func:`simulate`; the state carries over from block to
    block, so the session is one continuous realisation. ``next_block(n)``
    returns (states (n, N), z (n, m)).
    """

    def __init__(
        self,
        truth: BankDesign,
        *,
        initial_covariance: FloatArray,
        white_var: FloatArray,
        dt_s: float,
        seed: int,
    ) -> None:
        if not truth.augmented:
            raise ModelError("the true system must carry the error state (an augmented design)")
        self.truth = truth
        self.dt_s = dt_s
        phi, q = truth.transition(dt_s)
        self._phi_t = phi.T
        self._q_sqrt_t = psd_sqrt(q).T
        self._v_sigma = np.sqrt(np.asarray(white_var, dtype=np.float64))
        self._rng = np.random.default_rng(seed)
        self._state = psd_sqrt(initial_covariance) @ self._rng.standard_normal(truth.n_states)
        self._started = False

    def next_block(self, n: int) -> tuple[FloatArray, FloatArray]:
        """The next ``n`` epochs: true states (n, N) and measurements (n, m)."""
        N, m = self.truth.n_states, self.truth.n_meas
        w = self._rng.standard_normal((n, N)) @ self._q_sqrt_t
        v = self._rng.standard_normal((n, m)) * self._v_sigma
        states = np.empty((n, N))
        s = self._state
        for k in range(n):
            if self._started or k > 0:
                s = s @ self._phi_t + w[k]
            states[k] = s
        self._started = True
        self._state = s
        return states, states @ self.truth.H.T + v


# -- realistic scenarios: a car on a street grid, a receiver error that one GM2 does not fit --


@dataclass(frozen=True, slots=True)
class CityDriveSpec:
    """Stop-and-go driving on a street grid (issue 9's "realistic simulated drive").

    A leg: standing ``stop_s`` (uniform), accelerating at ``turn_accel_mps2`` to
    ``turn_speed_mps``, a 90-degree turn left or right on an arc of ``turn_radius_m`` at that
    speed (lateral acceleration v^2/r), accelerating at a (uniform in [``accel_min_mps2``,
    ``accel_max_mps2``]) to a cruise speed (uniform in ``cruise_mps``), cruising, and braking
    at b (uniform in [``brake_min_mps2``, ``brake_max_mps2``]) to a stop; the straight part
    is ``leg_m`` long (uniform). The road is flat (the height does not change)."""

    leg_m: tuple[float, float] = (150.0, 400.0)
    cruise_mps: tuple[float, float] = (10.0, 14.0)
    accel_min_mps2: float = 1.0
    accel_max_mps2: float = 3.0
    brake_min_mps2: float = 2.0
    brake_max_mps2: float = 5.0
    stop_s: tuple[float, float] = (20.0, 40.0)
    turn_speed_mps: float = 4.0
    turn_radius_m: float = 10.0
    turn_accel_mps2: float = 1.5


@dataclass(frozen=True, slots=True)
class ReceiverErrorSpec:
    """A receiver's position and Doppler errors, per axis (east, north, up).

    Position: a slow second-order Gauss-Markov process (``slow_beta_per_s``, sigma
    ``slow_sigma_m``), a fast first-order one (correlation time ``fast_tau_s``, sigma
    ``fast_sigma_m``), white noise ``white_sigma_m``, and a step level that jumps at
    satellite changes (intervals uniform in ``step_interval_s``, each axis by
    +-U(``step_m``); a jump that would take the level beyond ``step_m[1]`` goes the other
    way, so it stays bounded); on a share ``position_outlier_rate`` of epochs a horizontal
    outlier of length U(``position_outlier_m``) in a uniform direction.
    Doppler velocity: white ``doppler_sigma_mps`` per axis, and on a share
    ``doppler_outlier_rate`` of epochs an outlier N(0, ``doppler_outlier_sigma_mps``^2) per
    axis. Outages (no fix): durations U(``outage_s``), starts U(``outage_interval_s``) apart.
    """

    slow_beta_per_s: float = 5e-4
    slow_sigma_m: tuple[float, float, float] = (1.5, 1.5, 3.0)
    fast_tau_s: float = 60.0
    fast_sigma_m: float = 0.7
    white_sigma_m: float = 0.3
    step_m: tuple[float, float] = (0.5, 1.5)
    step_interval_s: tuple[float, float] = (900.0, 1500.0)
    position_outlier_rate: float = 0.005
    position_outlier_m: tuple[float, float] = (20.0, 80.0)
    doppler_sigma_mps: float = 0.05
    doppler_outlier_rate: float = 0.01
    doppler_outlier_sigma_mps: float = 20.0
    outage_s: tuple[float, float] = (10.0, 40.0)
    outage_interval_s: tuple[float, float] = (420.0, 900.0)


#: Issue 9's realistic simulated drive, fixed: 20 seeds of 2 h at 1 Hz.
REALISTIC_DRIVE = CityDriveSpec()
REALISTIC_ERROR = ReceiverErrorSpec()
REALISTIC_SEEDS = tuple(range(1, 21))
REALISTIC_EPOCHS = 7200
#: Stop-and-go with harder manoeuvres: accelerating at up to 4 m/s^2, braking at up to 8.
STOP_AND_GO_DRIVE = CityDriveSpec(accel_max_mps2=4.0, brake_max_mps2=8.0)


@dataclass(frozen=True, slots=True, eq=False)
class CityBlock:
    """Consecutive epochs of a simulated drive (n epochs, ENU metres in the site's frame).

    ``t_s`` (n,) seconds from the start; ``true_pos_m``, ``true_vel_mps``, ``true_acc_mps2``
    (n, 3) the antenna's truth; ``pos_m`` (n, 3) and ``vel_mps`` (n, 3) what the receiver
    reports; ``fix`` (n,) False during an outage (pos/vel NaN then); ``pos_outlier`` and
    ``vel_outlier`` (n,) the epochs with an outlier; ``steps`` (n,) True where the step
    level jumped."""

    t_s: FloatArray
    true_pos_m: FloatArray
    true_vel_mps: FloatArray
    true_acc_mps2: FloatArray
    pos_m: FloatArray
    vel_mps: FloatArray
    fix: NDArray[np.bool_]
    pos_outlier: NDArray[np.bool_]
    vel_outlier: NDArray[np.bool_]
    steps: NDArray[np.bool_]


@dataclass(frozen=True, slots=True)
class _Segment:
    """Constant tangential acceleration ``a`` and yaw rate ``omega`` for ``duration_s``."""

    t0_s: float
    duration_s: float
    e0_m: float
    n0_m: float
    heading0_rad: float  # direction of travel, counter-clockwise from east
    v0_mps: float
    a_mps2: float
    omega_rad_s: float

    def end(self) -> tuple[float, float, float, float]:
        """(east, north, heading, speed) at the segment's end."""
        e, n, h, v = _segment_state(self, np.array([self.duration_s]))[:4]
        return float(e[0]), float(n[0]), float(h[0]), float(v[0])


def _segment_state(
    seg: _Segment, tau_s: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """East, north, heading and speed ``tau_s`` into a segment: straight with constant
    acceleration (s = v0 t + a t^2 / 2 along the heading), or an arc at constant speed
    (E = E0 + v/w (sin(h0 + w t) - sin h0), N = N0 - v/w (cos(h0 + w t) - cos h0))."""
    v = seg.v0_mps + seg.a_mps2 * tau_s
    if seg.omega_rad_s == 0.0:
        s = seg.v0_mps * tau_s + 0.5 * seg.a_mps2 * tau_s * tau_s
        h = np.full_like(tau_s, seg.heading0_rad)
        return (
            seg.e0_m + s * math.cos(seg.heading0_rad),
            seg.n0_m + s * math.sin(seg.heading0_rad),
            h,
            v,
        )
    h = seg.heading0_rad + seg.omega_rad_s * tau_s
    r = seg.v0_mps / seg.omega_rad_s
    e = seg.e0_m + r * (np.sin(h) - math.sin(seg.heading0_rad))
    n = seg.n0_m - r * (np.cos(h) - math.cos(seg.heading0_rad))
    return e, n, h, v


class CitySimulator:
    """One seeded drive generated block by block (:meth:`next_block`): the same epochs
    whatever the block sizes, since every random part has its own stream."""

    def __init__(
        self,
        seed: int,
        drive: CityDriveSpec = REALISTIC_DRIVE,
        error: ReceiverErrorSpec = REALISTIC_ERROR,
        dt_s: float = 1.0,
    ) -> None:
        self.drive, self.error, self.dt_s = drive, error, dt_s
        # one stream per random part, each drawn in epoch order: blocks do not change them
        streams = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(9)]
        self._rng_motion, self._rng_slow, self._rng_fast, self._rng_white = streams[:4]
        self._rng_outlier, self._rng_events = streams[4:6]
        self._rng_doppler, self._rng_doppler_mask, self._rng_doppler_outlier = streams[6:]
        self._segments: list[_Segment] = []
        self._heading = float(self._rng_motion.uniform(0.0, 2.0 * math.pi))
        self._k = 0
        e = error
        self._slow = [ErrorModel(e.slow_beta_per_s, s) for s in e.slow_sigma_m]
        self._slow_tr = [error_transition(m, dt_s) for m in self._slow]
        self._slow_state = np.array(
            [
                psd_sqrt(m.stationary_covariance) @ self._rng_slow.standard_normal(2)
                for m in self._slow
            ]
        )
        self._fast_phi = math.exp(-dt_s / e.fast_tau_s)
        self._fast_state = e.fast_sigma_m * self._rng_fast.standard_normal(3)
        self._level = np.zeros(3)
        self._next_step_s = float(self._rng_events.uniform(*e.step_interval_s))
        self._next_outage_s = float(self._rng_events.uniform(*e.outage_interval_s))
        self._outage_end_s = -1.0

    # -- motion --------------------------------------------------------------------------

    def _append(self, duration_s: float, v0: float, a: float, omega: float) -> None:
        if self._segments:
            last = self._segments[-1]
            e0, n0, h0, _ = last.end()
            t0 = last.t0_s + last.duration_s
        else:
            e0 = n0 = t0 = 0.0
            h0 = self._heading
        self._segments.append(_Segment(t0, duration_s, e0, n0, h0, v0, a, omega))

    def _add_leg(self) -> None:
        d, rng = self.drive, self._rng_motion
        vt = d.turn_speed_mps
        self._append(float(rng.uniform(*d.stop_s)), 0.0, 0.0, 0.0)
        self._append(vt / d.turn_accel_mps2, 0.0, d.turn_accel_mps2, 0.0)
        side = 1.0 if rng.uniform() < 0.5 else -1.0
        omega = side * vt / d.turn_radius_m
        self._append(0.5 * math.pi / abs(omega), vt, 0.0, omega)
        cruise = float(rng.uniform(*d.cruise_mps))
        a = float(rng.uniform(d.accel_min_mps2, d.accel_max_mps2))
        b = float(rng.uniform(d.brake_min_mps2, d.brake_max_mps2))
        leg = float(rng.uniform(*d.leg_m))
        d_acc = (cruise * cruise - vt * vt) / (2.0 * a)
        d_brake = cruise * cruise / (2.0 * b)
        self._append((cruise - vt) / a, vt, a, 0.0)
        self._append(max(leg - d_acc - d_brake, 0.0) / cruise, cruise, 0.0, 0.0)
        self._append(cruise / b, cruise, -b, 0.0)

    def _motion(self, t_s: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        while not self._segments or (
            self._segments[-1].t0_s + self._segments[-1].duration_s <= t_s[-1]
        ):
            self._add_leg()
        starts = np.array([s.t0_s for s in self._segments])
        which = np.searchsorted(starts, t_s, side="right") - 1
        n = t_s.shape[0]
        pos, vel, acc = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
        for k in np.unique(which):
            seg = self._segments[int(k)]
            rows = which == k
            e, nn, h, v = _segment_state(seg, t_s[rows] - seg.t0_s)
            pos[rows, 0], pos[rows, 1] = e, nn
            c, s = np.cos(h), np.sin(h)
            vel[rows, 0], vel[rows, 1] = v * c, v * s
            # tangential a along the heading, centripetal v * omega across it
            lat = v * seg.omega_rad_s
            acc[rows, 0] = seg.a_mps2 * c - lat * s
            acc[rows, 1] = seg.a_mps2 * s + lat * c
        first_needed = int(which.min())
        if first_needed > 1:  # segments wholly in the past are not needed again
            del self._segments[: first_needed - 1]
        return pos, vel, acc

    # -- the receiver ----------------------------------------------------------------------

    def next_block(self, n: int) -> CityBlock:
        """The next ``n`` epochs."""
        e = self.error
        t = (self._k + np.arange(n, dtype=np.float64)) * self.dt_s
        self._k += n
        true_pos, true_vel, true_acc = self._motion(t)
        slow = np.empty((n, 3))
        w_slow = self._rng_slow.standard_normal((n, 3, 2))
        q_sqrt = [psd_sqrt(q) for _, q in self._slow_tr]
        fast = np.empty((n, 3))
        w_fast = self._rng_fast.standard_normal((n, 3)) * (
            e.fast_sigma_m * math.sqrt(1.0 - self._fast_phi**2)
        )
        for k in range(n):
            for axis in range(3):
                phi, _ = self._slow_tr[axis]
                self._slow_state[axis] = (
                    phi @ self._slow_state[axis] + q_sqrt[axis] @ w_slow[k, axis]
                )
            slow[k] = self._slow_state[:, 0]
            self._fast_state = self._fast_phi * self._fast_state + w_fast[k]
            fast[k] = self._fast_state
        white = self._rng_white.standard_normal((n, 3)) * e.white_sigma_m
        level = np.empty((n, 3))
        steps = np.zeros(n, dtype=bool)
        fix = np.ones(n, dtype=bool)
        for k in range(n):
            if t[k] >= self._next_step_s:
                jump = self._rng_events.uniform(*e.step_m, size=3)
                jump *= np.where(self._rng_events.uniform(size=3) < 0.5, -1.0, 1.0)
                beyond = np.abs(self._level + jump) > e.step_m[1]
                self._level += np.where(beyond, -jump, jump)
                self._next_step_s += float(self._rng_events.uniform(*e.step_interval_s))
                steps[k] = True
            level[k] = self._level
            if t[k] >= self._next_outage_s:
                self._outage_end_s = t[k] + float(self._rng_events.uniform(*e.outage_s))
                self._next_outage_s += float(self._rng_events.uniform(*e.outage_interval_s))
            fix[k] = t[k] >= self._outage_end_s
        u = self._rng_outlier.uniform(size=(n, 3))
        pos_outlier = u[:, 0] < e.position_outlier_rate
        length = e.position_outlier_m[0] + u[:, 1] * (
            e.position_outlier_m[1] - e.position_outlier_m[0]
        )
        angle = 2.0 * math.pi * u[:, 2]
        outlier = np.zeros((n, 3))
        outlier[pos_outlier, 0] = (length * np.cos(angle))[pos_outlier]
        outlier[pos_outlier, 1] = (length * np.sin(angle))[pos_outlier]
        pos = true_pos + slow + fast + white + level + outlier
        vel = true_vel + e.doppler_sigma_mps * self._rng_doppler.standard_normal((n, 3))
        vel_outlier = self._rng_doppler_mask.uniform(size=n) < e.doppler_outlier_rate
        big = self._rng_doppler_outlier.standard_normal((n, 3)) * e.doppler_outlier_sigma_mps
        vel[vel_outlier] += big[vel_outlier]
        pos[~fix] = np.nan
        vel[~fix] = np.nan
        return CityBlock(
            t, true_pos, true_vel, true_acc, pos, vel, fix,
            pos_outlier & fix, vel_outlier & fix, steps,
        )  # fmt: skip


def simulate_city_drive(
    seed: int,
    epochs: int = REALISTIC_EPOCHS,
    drive: CityDriveSpec = REALISTIC_DRIVE,
    error: ReceiverErrorSpec = REALISTIC_ERROR,
) -> CityBlock:
    """One seeded drive of ``epochs`` epochs at 1 Hz (:class:`CitySimulator` in one block)."""
    return CitySimulator(seed, drive, error).next_block(epochs)
